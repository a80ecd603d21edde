"""The only SUMO adapter: binaries, scenarios, network build, the network reader, intersections, demand, libsumo runs, SUMO pose conversion."""

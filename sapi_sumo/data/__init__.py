"""The dataset: config, plan, windows, samples, the tracks reader, shards, manifest, builder, the torch stream."""

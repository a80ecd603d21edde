<edges>
    <edge id="W_in_up" from="Wf" to="Ws" priority="3" numLanes="2" speed="13.89" width="3.50"/>
    <!-- last 50 m before the centre: solid lines, no lane change (class custom1 is never simulated) -->
    <edge id="W_in" from="Ws" to="C" priority="3" numLanes="2" speed="13.89" width="3.50">
        <lane index="0" changeLeft="custom1" changeRight="custom1"/>
        <lane index="1" changeLeft="custom1" changeRight="custom1"/>
    </edge>
    <edge id="W_out" from="C" to="Wf" priority="3" numLanes="2" speed="13.89" width="3.50"/>
    <edge id="E_in_up" from="Ef" to="Es" priority="3" numLanes="3" speed="13.89" width="3.50"/>
    <!-- last 50 m before the centre: solid lines, no lane change (class custom1 is never simulated) -->
    <edge id="E_in" from="Es" to="C" priority="3" numLanes="3" speed="13.89" width="3.50">
        <lane index="0" changeLeft="custom1" changeRight="custom1"/>
        <lane index="1" changeLeft="custom1" changeRight="custom1"/>
        <lane index="2" changeLeft="custom1" changeRight="custom1"/>
    </edge>
    <edge id="E_out" from="C" to="Ef" priority="3" numLanes="2" speed="13.89" width="3.50"/>
    <edge id="S_in_up" from="Sf" to="Ss" priority="1" numLanes="2" speed="13.89" width="3.50"/>
    <!-- last 50 m before the centre: solid lines, no lane change (class custom1 is never simulated) -->
    <edge id="S_in" from="Ss" to="C" priority="1" numLanes="2" speed="13.89" width="3.50">
        <lane index="0" changeLeft="custom1" changeRight="custom1"/>
        <lane index="1" changeLeft="custom1" changeRight="custom1"/>
    </edge>
    <edge id="S_out" from="C" to="Sf" priority="1" numLanes="1" speed="13.89" width="3.50"/>
</edges>

<!-- Four-leg signalised intersection: 3 approach lanes (right+straight, straight, left-only) and 2 exit lanes per leg -->
<nodes>
    <node id="C" x="0.00" y="0.00" type="traffic_light"/>
    <node id="Wf" x="-250.00" y="0.00" type="priority"/>
    <node id="Ws" x="-50.00" y="0.00" type="priority"/>
    <node id="Ef" x="250.00" y="0.00" type="priority"/>
    <node id="Es" x="50.00" y="0.00" type="priority"/>
    <node id="Sf" x="0.00" y="-250.00" type="priority"/>
    <node id="Ss" x="0.00" y="-50.00" type="priority"/>
    <node id="Nf" x="0.00" y="250.00" type="priority"/>
    <node id="Ns" x="0.00" y="50.00" type="priority"/>
</nodes>

<?xml version="1.0" encoding="UTF-8"?>
<edges>
    <edge id="approach" from="start" to="split" numLanes="4" speed="30.0" width="4.0" priority="2"/>
    <edge id="mainline" from="split" to="end" numLanes="3" speed="30.0" width="4.0" priority="2"/>
    <edge id="ramp" from="split" to="rampmid" numLanes="1" speed="30.0" width="4.0" priority="1"
          shape="1000.0,-12.0 1500.0,-12.0" length="500.0"/>
    <edge id="rampend" from="rampmid" to="rampend" numLanes="1" speed="30.0" width="4.0" priority="1"/>
</edges>

<?xml version="1.0" encoding="UTF-8"?>
<!-- networks/exit with an off-ramp that bends away to the right after 400 m (SUMO draws it,
     highway-env's straight lanes cannot). Built with internal junction lanes. -->
<edges>
    <edge id="approach" from="start" to="split" numLanes="4" speed="30.0" width="4.0" priority="2"/>
    <edge id="mainline" from="split" to="end" numLanes="3" speed="30.0" width="4.0" priority="2"/>
    <edge id="ramp" from="split" to="rampend" numLanes="1" speed="30.0" width="4.0" priority="1"
          shape="1000.0,-12.0 1400.0,-12.0 2000.0,-200.0"/>
</edges>

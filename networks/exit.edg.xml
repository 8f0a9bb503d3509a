<?xml version="1.0" encoding="UTF-8"?>
<!-- Lanes of highway-env's width (4 m) and speed limit (30 m/s) on every edge. The mainline's
     3 lanes continue approach lanes 1-3 (its geometry line is the approach's, lanes spread
     to the right); the ramp's one lane continues approach lane 0 in a straight line (shape
     12 m to the right, length stated so that lane positions equal x). The choice of route
     is the lane at the split: exit.con.xml connects lane 0 to the ramp only. -->
<edges xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/edges_file.xsd">
    <edge id="approach" from="start" to="split" numLanes="4" speed="30.0" width="4.0" priority="2"/>
    <edge id="mainline" from="split" to="end" numLanes="3" speed="30.0" width="4.0" priority="2"/>
    <edge id="ramp" from="split" to="rampend" numLanes="1" speed="30.0" width="4.0" priority="1"
          shape="1000.0,-12.0 2000.0,-12.0" length="1000.0"/>
</edges>

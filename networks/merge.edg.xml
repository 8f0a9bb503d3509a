<?xml version="1.0" encoding="UTF-8"?>
<!-- Lanes of highway-env's width (4 m) and speed limit (30 m/s). approach: the ramp (lane 0)
     beside the highway's 3 lanes; no lane change between lanes 0 and 1 (changeLeft /
     changeRight allow the authority class only: a barrier for every other vehicle, as
     merge-v0's ramp lanes are `forbidden`). accel: the ramp's lane goes on as an
     acceleration lane, where vehicles change into the highway's rightmost lane. mainline:
     the 3 highway lanes; the acceleration lane ends at x = 700 m (merge.con.xml gives it no
     connection). Every edge's geometry line is its left edge, so the lanes of all three
     line up. -->
<edges xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/edges_file.xsd">
    <edge id="approach" from="start" to="join" numLanes="4" speed="30.0" width="4.0" priority="2">
        <lane index="0" changeLeft="authority"/>
        <lane index="1" changeRight="authority"/>
    </edge>
    <edge id="accel" from="join" to="drop" numLanes="4" speed="30.0" width="4.0" priority="2"/>
    <edge id="mainline" from="drop" to="end" numLanes="3" speed="30.0" width="4.0" priority="2"/>
</edges>

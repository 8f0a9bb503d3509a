<?xml version="1.0" encoding="UTF-8"?>

<net version="1.20" junctionCornerDetail="5" limitTurnSpeed="5.50" xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/net_file.xsd">

    <location netOffset="0.00,0.00" convBoundary="0.00,0.00,2000.00,0.00" origBoundary="0.00,0.00,2000.00,0.00" projParameter="!"/>

    <edge id="accel" from="join" to="drop" priority="2">
        <lane id="accel_0" index="0" speed="30.00" length="200.00" width="4.00" shape="500.00,-14.00 700.00,-14.00"/>
        <lane id="accel_1" index="1" speed="30.00" length="200.00" width="4.00" shape="500.00,-10.00 700.00,-10.00"/>
        <lane id="accel_2" index="2" speed="30.00" length="200.00" width="4.00" shape="500.00,-6.00 700.00,-6.00"/>
        <lane id="accel_3" index="3" speed="30.00" length="200.00" width="4.00" shape="500.00,-2.00 700.00,-2.00"/>
    </edge>
    <edge id="approach" from="start" to="join" priority="2">
        <lane id="approach_0" index="0" speed="30.00" length="500.00" width="4.00" shape="0.00,-14.00 500.00,-14.00" changeLeft="authority"/>
        <lane id="approach_1" index="1" speed="30.00" length="500.00" width="4.00" shape="0.00,-10.00 500.00,-10.00" changeRight="authority"/>
        <lane id="approach_2" index="2" speed="30.00" length="500.00" width="4.00" shape="0.00,-6.00 500.00,-6.00"/>
        <lane id="approach_3" index="3" speed="30.00" length="500.00" width="4.00" shape="0.00,-2.00 500.00,-2.00"/>
    </edge>
    <edge id="mainline" from="drop" to="end" priority="2">
        <lane id="mainline_0" index="0" speed="30.00" length="1300.00" width="4.00" shape="700.00,-10.00 2000.00,-10.00"/>
        <lane id="mainline_1" index="1" speed="30.00" length="1300.00" width="4.00" shape="700.00,-6.00 2000.00,-6.00"/>
        <lane id="mainline_2" index="2" speed="30.00" length="1300.00" width="4.00" shape="700.00,-2.00 2000.00,-2.00"/>
    </edge>

    <junction id="drop" type="priority" x="700.00" y="0.00" incLanes="accel_0 accel_1 accel_2 accel_3" intLanes="" shape="700.00,0.00 700.00,-16.00 700.00,0.00" radius="0.00">
        <request index="0" response="000" foes="000"/>
        <request index="1" response="000" foes="000"/>
        <request index="2" response="000" foes="000"/>
    </junction>
    <junction id="end" type="dead_end" x="2000.00" y="0.00" incLanes="mainline_0 mainline_1 mainline_2" intLanes="" shape="2000.00,-12.00 2000.00,0.00"/>
    <junction id="join" type="priority" x="500.00" y="0.00" incLanes="approach_0 approach_1 approach_2 approach_3" intLanes="" shape="500.00,0.00 500.00,-16.00 500.00,0.00" radius="0.00">
        <request index="0" response="0000" foes="0000"/>
        <request index="1" response="0000" foes="0000"/>
        <request index="2" response="0000" foes="0000"/>
        <request index="3" response="0000" foes="0000"/>
    </junction>
    <junction id="start" type="dead_end" x="0.00" y="0.00" incLanes="" intLanes="" shape="0.00,0.00 0.00,-16.00"/>

    <connection from="accel" to="mainline" fromLane="1" toLane="0" dir="s" state="M"/>
    <connection from="accel" to="mainline" fromLane="2" toLane="1" dir="s" state="M"/>
    <connection from="accel" to="mainline" fromLane="3" toLane="2" dir="s" state="M"/>
    <connection from="approach" to="accel" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from="approach" to="accel" fromLane="1" toLane="1" dir="s" state="M"/>
    <connection from="approach" to="accel" fromLane="2" toLane="2" dir="s" state="M"/>
    <connection from="approach" to="accel" fromLane="3" toLane="3" dir="s" state="M"/>

</net>

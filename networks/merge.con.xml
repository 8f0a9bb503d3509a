<?xml version="1.0" encoding="UTF-8"?>
<!-- Every lane goes on in its own lane; accel lane 0 (the acceleration lane) has no
     connection onto the mainline: it ends at the drop, and a vehicle on it must change
     into the highway's rightmost lane before then. -->
<connections xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/connections_file.xsd">
    <connection from="approach" to="accel" fromLane="0" toLane="0"/>
    <connection from="approach" to="accel" fromLane="1" toLane="1"/>
    <connection from="approach" to="accel" fromLane="2" toLane="2"/>
    <connection from="approach" to="accel" fromLane="3" toLane="3"/>
    <connection from="accel" to="mainline" fromLane="1" toLane="0"/>
    <connection from="accel" to="mainline" fromLane="2" toLane="1"/>
    <connection from="accel" to="mainline" fromLane="3" toLane="2"/>
</connections>

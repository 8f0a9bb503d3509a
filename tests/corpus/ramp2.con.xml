<?xml version="1.0" encoding="UTF-8"?>
<!-- Lane 0 of the approach leads onto the ramp only, lanes 1-3 onto the mainline only: the
     lane a vehicle holds at the split decides its route. -->
<connections xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/connections_file.xsd">
    <connection from="approach" to="ramp" fromLane="0" toLane="0"/>
    <connection from="approach" to="mainline" fromLane="1" toLane="0"/>
    <connection from="approach" to="mainline" fromLane="2" toLane="1"/>
    <connection from="approach" to="mainline" fromLane="3" toLane="2"/>
</connections>

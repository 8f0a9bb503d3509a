<?xml version="1.0" encoding="UTF-8"?>
<!-- A copy of networks/exit's file of this kind (tests/test_scenario_integrity.py builds the corpus at test time). -->
<connections xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/connections_file.xsd">
    <connection from="approach" to="ramp" fromLane="0" toLane="0"/>
    <connection from="approach" to="mainline" fromLane="1" toLane="0"/>
    <connection from="approach" to="mainline" fromLane="2" toLane="1"/>
    <connection from="approach" to="mainline" fromLane="3" toLane="2"/>
</connections>

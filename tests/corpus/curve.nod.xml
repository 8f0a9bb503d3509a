<?xml version="1.0" encoding="UTF-8"?>
<!-- A copy of networks/exit's file of this kind (tests/test_scenario_integrity.py builds the corpus at test time). -->
<nodes xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/nodes_file.xsd">
    <node id="start" x="0.0" y="0.0"/>
    <node id="split" x="1000.0" y="0.0" radius="0"/>
    <node id="end" x="2000.0" y="0.0"/>
    <node id="rampend" x="2000.0" y="-12.0"/>
</nodes>

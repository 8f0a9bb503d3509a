<?xml version="1.0" encoding="UTF-8"?>
<!-- Straight 5-lane highway, 4 km, for the 30-agent population (scenarios/crowd30.xml).
     Build: netconvert -n 5lane.nod.xml -e 5lane.edg.xml -o 5lane.net.xml (see networks/build.py). -->
<nodes xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/nodes_file.xsd">
    <node id="start" x="0.0" y="0.0"/>
    <node id="end" x="4000.0" y="0.0"/>
</nodes>

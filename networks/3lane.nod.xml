<?xml version="1.0" encoding="UTF-8"?>
<!-- Straight 3-lane highway, 2.5 km, for scenarios/dense.xml.
     Build: python networks/build.py 3lane. -->
<nodes xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/nodes_file.xsd">
    <node id="start" x="0.0" y="0.0"/>
    <node id="end" x="2500.0" y="0.0"/>
</nodes>

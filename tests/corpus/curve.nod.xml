<?xml version="1.0" encoding="UTF-8"?>
<!-- A 4-lane highway with an off-ramp on the right (scenarios/exit.xml), in the manner of
     highway-env's exit-v0 road: 1 km of approach, then the rightmost lane becomes the ramp
     and the three others go on as the mainline, both 1 km long and parallel.
     Build: python networks/build.py exit (netconvert with exit.edg.xml, exit.con.xml and
     the options in exit.netccfg). -->
<nodes xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/nodes_file.xsd">
    <node id="start" x="0.0" y="0.0"/>
    <node id="split" x="1000.0" y="0.0" radius="0"/>
    <node id="end" x="2000.0" y="0.0"/>
    <node id="rampend" x="2000.0" y="-12.0"/>
</nodes>

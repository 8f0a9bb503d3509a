<?xml version="1.0" encoding="UTF-8"?>
<!-- An on-ramp joining the rightmost lane of a 3-lane highway (scenarios/merge.xml), in the
     manner of highway-env's merge-v0 road with straight lanes: 500 m of approach on which
     the ramp runs beside the highway behind a barrier, a 200 m acceleration lane, then
     1300 m of 3-lane mainline after the ramp's lane has ended.
     Build: sumo-grid build-networks merge (netconvert with merge.edg.xml, merge.con.xml and
     the options in merge.netccfg). -->
<nodes xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/nodes_file.xsd">
    <node id="start" x="0.0" y="0.0"/>
    <node id="join" x="500.0" y="0.0" radius="0"/>
    <node id="drop" x="700.0" y="0.0" radius="0"/>
    <node id="end" x="2000.0" y="0.0"/>
</nodes>

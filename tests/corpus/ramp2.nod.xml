<?xml version="1.0" encoding="UTF-8"?>
<!-- networks/exit with its off-ramp in two edges, ramp (500 m) then rampend (500 m). -->
<nodes>
    <node id="start" x="0.0" y="0.0"/>
    <node id="split" x="1000.0" y="0.0" radius="0"/>
    <node id="end" x="2000.0" y="0.0"/>
    <node id="rampmid" x="1500.0" y="-12.0"/>
    <node id="rampend" x="2000.0" y="-12.0"/>
</nodes>

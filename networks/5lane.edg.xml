<?xml version="1.0" encoding="UTF-8"?>
<!-- One edge with 5 lanes of highway-env's width (4 m) and speed limit (30 m/s).
     Edge ids avoid '_' because SUMO lane ids are <edge>_<index>. -->
<edges xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/edges_file.xsd">
    <edge id="highway" from="start" to="end" numLanes="5" speed="30.0" width="4.0" priority="1"/>
</edges>

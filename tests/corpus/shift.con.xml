<?xml version="1.0" encoding="UTF-8"?>
<!-- The new lane on the right: wide lanes 0 and 1 go on as narrow lanes 1 and 2. -->
<connections>
    <connection from="wide" to="narrow" fromLane="0" toLane="1"/>
    <connection from="wide" to="narrow" fromLane="1" toLane="2"/>
</connections>

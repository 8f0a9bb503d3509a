<?xml version="1.0" encoding="UTF-8"?>
<!-- netconvert drops the rightmost lane: wide lanes 1 and 2 go on as narrow lanes 0 and 1,
     wide lane 0 ends at the junction. -->
<edges>
    <edge id="wide" from="start" to="drop" numLanes="3" speed="30.0" width="4.0"/>
    <edge id="narrow" from="drop" to="end" numLanes="2" speed="30.0" width="4.0"/>
</edges>

<?xml version="1.0" encoding="UTF-8"?>
<!-- A 2-lane road that widens to 3 lanes at x = 500 (netconvert adds the lane on the left; shift.con.xml puts it on the right). -->
<edges>
    <edge id="wide" from="start" to="drop" numLanes="2" speed="30.0" width="4.0"/>
    <edge id="narrow" from="drop" to="end" numLanes="3" speed="30.0" width="4.0"/>
</edges>

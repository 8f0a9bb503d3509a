<?xml version="1.0" encoding="UTF-8"?>
<!-- A 3-lane road that narrows to 2 lanes at x = 500 (issue 21 item 4). -->
<nodes>
    <node id="start" x="0.0" y="0.0"/>
    <node id="drop" x="500.0" y="0.0"/>
    <node id="end" x="1500.0" y="0.0"/>
</nodes>

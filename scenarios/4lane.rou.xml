<?xml version="1.0" encoding="UTF-8"?>
<!-- Background traffic of scenarios/4lane.xml. The vehicle type copies highway-env's
     IDMVehicle (a_max 3, b 5, T 1.5 s, s0 5 m, delta 4, 5 m long) and its desired speeds of
     21-24 m/s (speedFactor 0.7-0.8 of the 30 m/s limit; the cars laid out at t = 0 get the
     twin's uniform draws instead). Lane changes use SUMO's LC2013 model set to change lanes as
     often, and to each side, as highway-v0's MOBIL drivers (politeness 0: no cooperation; no
     keep-right rule, but changes to the right for their own gain): lcCooperative="0",
     lcSpeedGain="0.1" and lcKeepRight="0.25" give 0.26 changes to the left and 0.31 to the
     right per vehicle-minute against MOBIL's 0.22 and 0.28 (IDLE agents, seeds 0-4), and a
     road whose lanes stay evenly filled. LC2013's defaults change lanes five times as often;
     without keep-right it never changes right (overtaking on the right is banned) and the
     traffic piles up in the left lanes. -->
<routes xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/routes_file.xsd">
    <vType id="background" carFollowModel="IDM" accel="3.0" decel="5.0" emergencyDecel="9.0"
           tau="1.5" minGap="5.0" delta="4" length="5.0" width="2.0" sigma="0"
           speedFactor="normc(0.75,0.05,0.7,0.8)"
           lcCooperative="0" lcSpeedGain="0.1" lcKeepRight="0.25"/>
    <route id="main" edges="highway"/>
    <flow id="lane0" route="main" type="background" begin="0" end="1e9" period="exp(0.1389)" departLane="0" departSpeed="max" departPos="base"/>
    <flow id="lane1" route="main" type="background" begin="0" end="1e9" period="exp(0.1389)" departLane="1" departSpeed="max" departPos="base"/>
    <flow id="lane2" route="main" type="background" begin="0" end="1e9" period="exp(0.1389)" departLane="2" departSpeed="max" departPos="base"/>
    <flow id="lane3" route="main" type="background" begin="0" end="1e9" period="exp(0.1389)" departLane="3" departSpeed="max" departPos="base"/>
</routes>

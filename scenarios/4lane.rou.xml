<?xml version="1.0" encoding="UTF-8"?>
<!-- Background traffic of scenarios/4lane.xml. The vehicle type copies highway-env's
     IDMVehicle (a_max 3, b 5, T 1.5 s, s0 5 m, delta 4, 5 m long) and its desired speeds of
     21-24 m/s (speedFactor 0.7-0.8 of the 30 m/s limit; the cars laid out at t = 0 get the
     twin's uniform draws instead). Lane changes use SUMO's LC2013 model set towards
     highway-v0's MOBIL drivers (politeness 0, a lane change only for the driver's own
     acceleration gain of 0.2 m/s^2, no keep-right rule): lcCooperative="0" (no changes or
     speed adjustments to help others), lcKeepRight="0" (no keep-right rule) and
     lcSpeedGain="0.3" (changes for speed gain less eager than LC2013's default 1; chosen
     among 0, 0.3, 0.5 and 1 by the crash rate and return of IDLE and FASTER agents in both
     simulators on seeds 0-19, see analysis/parity_report.py). -->
<routes xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/routes_file.xsd">
    <vType id="background" carFollowModel="IDM" accel="3.0" decel="5.0" emergencyDecel="9.0"
           tau="1.5" minGap="5.0" delta="4" length="5.0" width="2.0" sigma="0"
           speedFactor="normc(0.75,0.05,0.7,0.8)"
           lcCooperative="0" lcKeepRight="0" lcSpeedGain="0.3"/>
    <route id="main" edges="highway"/>
    <flow id="lane0" route="main" type="background" begin="0" end="1e9" period="exp(0.1389)" departLane="0" departSpeed="max" departPos="base"/>
    <flow id="lane1" route="main" type="background" begin="0" end="1e9" period="exp(0.1389)" departLane="1" departSpeed="max" departPos="base"/>
    <flow id="lane2" route="main" type="background" begin="0" end="1e9" period="exp(0.1389)" departLane="2" departSpeed="max" departPos="base"/>
    <flow id="lane3" route="main" type="background" begin="0" end="1e9" period="exp(0.1389)" departLane="3" departSpeed="max" departPos="base"/>
</routes>

<?xml version="1.0" encoding="UTF-8"?>
<!-- Background traffic of scenarios/merge.xml: 4lane.rou.xml's drivers (highway-env's
     IDMVehicle parameters, LC2013 set towards MOBIL) on networks/merge. 1500 vehicles/h on
     the highway (500 per lane in lanes 1-3) and 400 vehicles/h on the ramp (lane 0), all
     bound for the mainline: those on the ramp change into lane 1 on the acceleration lane
     on their own (SUMO's strategic lane changes are the background's, never the agents'). -->
<routes xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/routes_file.xsd">
    <vType id="background" carFollowModel="IDM" accel="3.0" decel="5.0" emergencyDecel="9.0"
           tau="1.5" minGap="5.0" delta="4" length="5.0" width="2.0" sigma="0"
           speedFactor="normc(0.75,0.05,0.7,0.8)"
           lcCooperative="0" lcSpeedGain="0.1" lcKeepRight="0.25"/>
    <route id="main" edges="approach accel mainline"/>
    <flow id="main1" route="main" type="background" begin="0" end="1e9" period="exp(0.1389)" departLane="1" departSpeed="max" departPos="base"/>
    <flow id="main2" route="main" type="background" begin="0" end="1e9" period="exp(0.1389)" departLane="2" departSpeed="max" departPos="base"/>
    <flow id="main3" route="main" type="background" begin="0" end="1e9" period="exp(0.1389)" departLane="3" departSpeed="max" departPos="base"/>
    <flow id="ramp0" route="main" type="background" begin="0" end="1e9" period="exp(0.1111)" departLane="0" departSpeed="max" departPos="base"/>
</routes>

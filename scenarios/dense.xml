<?xml version="1.0" encoding="UTF-8"?>
<!-- A harder setting than 4lane: 6 agents on a 3-lane highway in twice its traffic.

     Background: density="12" vehicles per km and lane (4lane has about 6), as Poisson flows
     of density x mean speed per lane that SUMO keeps running, and as 12 x 2.5 km x 3 lanes
     = 90 vehicles laid out along the road at t = 0 in both simulators. Six agents (three prefer
     lane 2, three lane 1; SUMO numbering: 0 is the rightmost lane) start anywhere in the
     spawn range, at least 25 m clear of every vehicle in their lane; lane 0, which no agent
     prefers, is held out. -->
<scenario name="dense" version="1">
  <description>6 agents, 3 lanes, 12 vehicles/km/lane: placement under dense traffic.</description>
  <network name="3lane"/>
  <timing step_length="0.1" decision_period="1.0" duration="40" warmup="0"/>
  <traffic density="12" speed_min="21" speed_max="24"/>
  <population initial_speed="25" spawn_min="200" spawn_max="800" spacing="25">
    <vtype length="5" width="2" accel="5" decel="5" max_speed="40"/>
    <group count="3" preferred_lane="2"/>
    <group count="3" preferred_lane="1"/>
  </population>
  <reward high_speed="1.0" collision="-0.5" lane_preference="0.1" route_preference="0.0"
          speed_min="20" speed_max="30" normalize="false"/>
  <observation vehicles="5" features="presence x y vx vy" perception="200" see_behind="false"/>
  <actions target_speeds="20 25 30"/>
  <finetune held_out_lane="0"/>
</scenario>

<?xml version="1.0" encoding="UTF-8"?>
<!-- 12 agents on the paper's 4-lane highway, with preferences DRAWN from a distribution.

     Lane indices are SUMO's: 0 is the RIGHTMOST lane. The group's preferred lanes are drawn
     uniformly over the lanes other than the held-out lane 0 (preferred_lane="drawn" without
     lane_weights), so 4 agents prefer each of lanes 1, 2, 3; which agent gets which lane is
     decided by seed="12", once, when the scenario loads: every episode and both simulators
     see the same population (it is written to a run's population.csv and run.json).

     Spawn range 200-800 m (4lane: 200-600): twelve agents keep spacing 30 m + length 5 m
     clear ahead and behind, (12 - 1) x 2 x 35 = 770 m of the 4 lanes x 600 m = 2400 m, so
     placement always finds room (scenario.loader.check_capacity); 4lane's background
     (4lane.rou.xml, 64 vehicles laid out at t = 0, about 6 per km and lane). Agents that
     start at 800 m still have 1.7 km, more than 40 s at 30 m/s, before the road ends. -->
<scenario name="crowd12" version="1">
  <description>12 agents, preferred lanes drawn uniformly over lanes 1-3 (seed 12); lane 0 held out.</description>
  <network name="4lane"/>
  <timing step_length="0.1" decision_period="1.0" duration="40" warmup="0"/>
  <traffic routes="4lane.rou.xml" vehicles="64"/>
  <population initial_speed="25" spawn_min="200" spawn_max="800" spacing="30" seed="12">
    <vtype length="5" width="2" accel="5" decel="5" max_speed="40"/>
    <group count="12" preferred_lane="drawn"/>
  </population>
  <reward high_speed="1.0" collision="-0.5" lane_preference="0.1" route_preference="0.0"
          speed_min="20" speed_max="30" normalize="false"/>
  <observation vehicles="5" features="presence x y vx vy" perception="200" see_behind="false">
    <range feature="x" min="-200" max="200"/>
    <range feature="y" min="-16" max="16"/>
    <range feature="vx" min="-80" max="80"/>
    <range feature="vy" min="-80" max="80"/>
  </observation>
  <actions target_speeds="20 25 30"/>
  <finetune held_out_lane="0"/>
</scenario>

<?xml version="1.0" encoding="UTF-8"?>
<!-- 30 agents on a 5-lane, 4 km highway (networks/5lane), preferences drawn by weight.

     Lane indices are SUMO's: 0 is the RIGHTMOST lane, held out for fine-tuning. The
     preferred lanes of the 30 agents are drawn with lane_weights "0 1 1 1 2": a fifth of
     them prefer each of lanes 1, 2, 3 and two fifths the leftmost lane 4, i.e. exactly 6,
     6, 6 and 12 agents; seed="30" decides which agent gets which, once, at load (the same
     population in every episode and both simulators; written to a run's population.csv).

     Spawn range 200-1400 m: thirty agents keep spacing 30 m + length 5 m clear ahead and
     behind, (30 - 1) x 2 x 35 = 2030 m of the 5 lanes x 1200 m = 6000 m, so placement always
     finds room (scenario.loader.check_capacity). Background: density="5" vehicles per km and
     lane (4lane has about 6), i.e. 5 x 4 km x 5 lanes = 100 vehicles laid out at t = 0 and
     kept up by SUMO's flows. Agents that start at 1400 m have 2.6 km, more than 40 s at
     30 m/s, before the road ends. -->
<scenario name="crowd30" version="1">
  <description>30 agents, 5 lanes, preferred lanes drawn with weights 0 1 1 1 2 (seed 30); lane 0 held out.</description>
  <network name="5lane"/>
  <timing step_length="0.1" decision_period="1.0" duration="40" warmup="0"/>
  <traffic density="5" speed_min="21" speed_max="24"/>
  <population initial_speed="25" spawn_min="200" spawn_max="1400" spacing="30" seed="30">
    <vtype length="5" width="2" accel="5" decel="5" max_speed="40"/>
    <group count="30" preferred_lane="drawn" lane_weights="0 1 1 1 2"/>
  </population>
  <reward high_speed="1.0" collision="-0.5" lane_preference="0.1" route_preference="0.0"
          speed_min="20" speed_max="30" normalize="false"/>
  <observation vehicles="5" features="presence x y vx vy" perception="200" see_behind="false"/>
  <actions target_speeds="20 25 30"/>
  <finetune held_out_lane="0"/>
</scenario>

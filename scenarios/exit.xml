<?xml version="1.0" encoding="UTF-8"?>
<!-- A choice of route (issue 13): 4 agents on networks/exit, a 4-lane approach of 1 km whose
     rightmost lane (SUMO lane 0) becomes a 1 km off-ramp while lanes 1-3 go on as the
     mainline. Two agents prefer the ramp, two the mainline, each with a lane preference on
     top (SUMO numbering, 0 = rightmost):
       agent_0: ramp,     lane 3 (leftmost: its lane and its route pull apart)
       agent_1: ramp,     lane 1 (one lane change to the right before the split)
       agent_2: mainline, lane 2
       agent_3: mainline, lane 3
     The agents start 200-600 m along the approach at 25 m/s, so they reach the split after
     16-32 s of the 40 s episode; from lane 3 the ramp takes three lane changes to the right
     in time. The lane an agent holds at the split decides its route, in both simulators
     (SUMO re-routes it by its lane; SUMO makes no lane change for an agent).
     route_preference is paid per decision once the agent's front has passed the split onto
     its preferred branch, 0 before the split (both routes share the approach) and 0 on
     the other branch; nobody reaches the end of a branch within 40 s.
     Background: 24 vehicles laid out along the approach at t = 0 (about 6 per km and lane,
     as 4lane), going on by their lane at the split; SUMO's flows (exit.rou.xml) feed both
     routes. Fine-tuning holds out lane 0, the exit lane, which no agent prefers.
     Version 2: the twin reports the branch once the front passes the split, as SUMO does. -->
<scenario name="exit" version="2">
  <description>Highway exit: agents 0-1 prefer the off-ramp, 2-3 the mainline; lanes 3, 1, 2, 3 on top.</description>
  <network name="exit"/>
  <timing step_length="0.1" decision_period="1.0" duration="40" warmup="0"/>
  <traffic routes="exit.rou.xml" vehicles="24"/>
  <population route="approach" initial_speed="25" spawn_min="200" spawn_max="600" spacing="30">
    <vtype length="5" width="2" accel="5" decel="5" max_speed="40"/>
    <agent preferred_route="ramp" preferred_lane="3"/>
    <agent preferred_route="ramp" preferred_lane="1"/>
    <agent preferred_route="mainline" preferred_lane="2"/>
    <agent preferred_route="mainline" preferred_lane="3"/>
  </population>
  <reward high_speed="1.0" collision="-0.5" lane_preference="0.1" route_preference="0.3"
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

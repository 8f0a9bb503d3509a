<?xml version="1.0" encoding="UTF-8"?>
<!-- An on-ramp merge (issue 35), highway-env's merge-v0 with straight lanes, on
     networks/merge: 500 m of approach where the ramp (lane 0) runs beside the highway's
     lanes 1-3 behind a barrier, a 200 m acceleration lane (x = 500-700 m) on which ramp
     traffic changes into lane 1, then the 3-lane mainline. Lane numbers are the
     approach's everywhere (SUMO numbering, 0 = rightmost): the ramp is lane 0 and the
     mainline keeps lanes 1-3, so a lane preference means the same lane before and after
     the junction. Two agents start on the ramp, two on the highway:
       agent_0: ramp,          prefers lane 1 (one change, into the rightmost lane)
       agent_1: ramp,          prefers lane 2 (two changes)
       agent_2: highway lane 1, prefers lane 2 (makes room for the ramp)
       agent_3: highway lane 2, prefers lane 1 (moves right, across the merging traffic)
     The agents start 250-450 m along the approach at 25 m/s, so they reach the
     acceleration lane after 2-10 s and its end after 10-18 s of the 40 s episode. An agent
     still in lane 0 when its front reaches x = 700 m drives into the lane's end and
     crashes (merge-v0 puts an obstacle there), in both simulators; the ego's x in the
     observation counts from that end. Background: 36 vehicles laid out at t = 0 (about
     5.4 per km and lane, the ramp's lane counted up to its end); SUMO's flows
     (merge.rou.xml: 1500 veh/h on the highway, 400 on the ramp) then raise that to 43-45
     (seed 0, over 120 s), while the twin, without inflow, thins. Fine-tuning holds out lane 3, which no agent prefers. -->
<scenario name="merge" version="1">
  <description>On-ramp merge: agents 0-1 on the ramp (prefer lanes 1, 2), 2-3 on the highway (prefer lanes 2, 1).</description>
  <network name="merge"/>
  <timing step_length="0.1" decision_period="1.0" duration="40" warmup="0"/>
  <traffic routes="merge.rou.xml" vehicles="36"/>
  <population route="approach accel mainline" initial_speed="25" spawn_min="250" spawn_max="450" spacing="30">
    <vtype length="5" width="2" accel="5" decel="5" max_speed="40"/>
    <agent start_lane="0" preferred_lane="1"/>
    <agent start_lane="0" preferred_lane="2"/>
    <agent start_lane="1" preferred_lane="2"/>
    <agent start_lane="2" preferred_lane="1"/>
  </population>
  <reward high_speed="1.0" collision="-0.5" lane_preference="0.1"
          speed_min="20" speed_max="30" normalize="false"/>
  <observation vehicles="5" features="presence x y vx vy" perception="200" see_behind="false">
    <range feature="x" min="-200" max="200"/>
    <range feature="y" min="-16" max="16"/>
    <range feature="vx" min="-80" max="80"/>
    <range feature="vy" min="-80" max="80"/>
  </observation>
  <actions target_speeds="20 25 30"/>
  <finetune held_out_lane="3"/>
</scenario>

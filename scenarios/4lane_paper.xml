<?xml version="1.0" encoding="UTF-8"?>
<!-- The paper's setting WITH THE PAPER'S REWARD (Chang et al. 2026, arXiv:2606.18537):
     lane preference 0.1, high speed 1, collision -0.5, no headway term. The default
     study's benchmark (make run, make study), recorded from the rule-based drivers
     (record.demonstrators=drivers): on this reward a crash costs half a step at full speed,
     so speed pays and the built-in references separate (random < IDLE < overtaker, careful
     lane keeper < overtaker, the crawler that slows to 20 m/s and holds its lane about 0.4
     of the overtaker; docs/results/benchmark.md). On 4lane.xml's reward (collision -7,
     headway -3) a surviving step is worth 0.875 of the span and the crawler ties the best
     driver. IPPO trained on this reward at the default budget does not keep its lane
     safely (docs/notes/one_reward.md), hence the drivers. Same road, traffic and agents as
     4lane.xml: network 4lane, route file 4lane.rou.xml.

     The paper's driving setting: 3 agents on a
     4-lane highway among background traffic, each preferring its own lane; the fourth lane
     is held out for fine-tuning.

     Lane indices here are SUMO's: 0 is the RIGHTMOST lane. highway-env numbers from the left,
     so the paper's lanes 0, 1, 2, 3 (highway-env indices) are SUMO lanes 3, 2, 1, 0:
       agent_0 prefers SUMO lane 3 (paper lane 0, leftmost)
       agent_1 prefers SUMO lane 2 (paper lane 1)
       agent_2 prefers SUMO lane 1 (paper lane 2)
       held out: SUMO lane 0 = the paper's "lane 3", highway-env's rightmost lane.

     Background traffic: 4 Poisson flows of 500 veh/h (one per lane) at 21-24 m/s, which keep
     about 64 vehicles on the 2.5 km road (about 6 per km and lane; 52-77 over 5 seeds of a
     120 s warm-up). A seeded reset lays vehicles="64" of them out along the road at t = 0 in
     both simulators (the same spots and speeds in SUMO and highway-env); SUMO's flows then
     keep the density constant, highway-env's background thins behind the agents. That is the
     order of highway-v0's 50 other vehicles. Version 2: traffic laid out at t = 0 instead of
     a 120 s warm-up, agents placed in the gaps of the traffic, and LC2013 background drivers
     set towards highway-env's MOBIL (see 4lane.rou.xml). -->
<scenario name="4lane_paper" version="1">
  <description>Paper setting and reward: 3 agents prefer lanes 3, 2, 1 (SUMO numbering); lane 0 held out.</description>
  <network name="4lane"/>
  <timing step_length="0.1" decision_period="1.0" duration="40" warmup="0"/>
  <traffic routes="4lane.rou.xml" vehicles="64"/>
  <population initial_speed="25" spawn_min="200" spawn_max="600" spacing="30">
    <vtype length="5" width="2" accel="5" decel="5" max_speed="40"/>
    <agent preferred_lane="3"/>
    <agent preferred_lane="2"/>
    <agent preferred_lane="1"/>
  </population>
  <reward high_speed="1.0" collision="-0.5" lane_preference="0.1" route_preference="0.0"
          headway="0.0" min_headway="1.5" speed_min="20" speed_max="30" normalize="false"/>
  <observation vehicles="5" features="presence x y vx vy" perception="200" see_behind="false">
    <range feature="x" min="-200" max="200"/>
    <range feature="y" min="-16" max="16"/>
    <range feature="vx" min="-80" max="80"/>
    <range feature="vy" min="-80" max="80"/>
  </observation>
  <actions target_speeds="20 25 30"/>
  <finetune held_out_lane="0"/>
</scenario>

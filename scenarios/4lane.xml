<?xml version="1.0" encoding="UTF-8"?>
<!-- The paper's driving setting (Chang et al. 2026, arXiv:2606.18537): 3 agents on a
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
     set towards highway-env's MOBIL (see 4lane.rou.xml).

     Version 3: the reward the demonstrators are trained on, recorded with and judged on
     (docs/notes/one_reward.md): lane preference 1.0, high speed 1.0, collision -7 and a
     headway penalty of 3 * clip(1 - time headway / 1.5 s, 0, 1), the coefficients that made
     IPPO's agents experts at the default budget when they were a training-only reward. The
     paper's coefficients (lane 0.1, speed 1, collision -0.5) pay speed and barely penalise
     a crash: IPPO trained on them does not keep its lane safely, and the demonstrators it
     did train scored below IDLE on that reward. They are kept in 4lane_paper.xml.
     Measured (python -m sumo_grid.run scenario=4lane seed=S stages=[ippo]
     ippo.eval_episodes=100, default budget, SUMO, seeds 0, 1, 2): every agent in its own
     lane 0.86-0.96 of its steps, crash rate 0.10-0.20, general return (normalised over
     [-7, 1] per step) 29.8-33.2 against IDLE's 21.6-25.7; slower than random (21.6-23.6
     against 24.9-25.8 m/s). Coefficients unchanged from the starting point: they met the
     bar on the first measurement. -->
<scenario name="4lane" version="3">
  <description>Paper setting: 3 agents prefer lanes 3, 2, 1 (SUMO numbering); lane 0 held out.</description>
  <network name="4lane"/>
  <timing step_length="0.1" decision_period="1.0" duration="40" warmup="0"/>
  <traffic routes="4lane.rou.xml" vehicles="64"/>
  <population initial_speed="25" spawn_min="200" spawn_max="600" spacing="30">
    <vtype length="5" width="2" accel="5" decel="5" max_speed="40"/>
    <agent preferred_lane="3"/>
    <agent preferred_lane="2"/>
    <agent preferred_lane="1"/>
  </population>
  <reward high_speed="1.0" collision="-7.0" lane_preference="1.0" route_preference="0.0"
          headway="-3.0" min_headway="1.5" speed_min="20" speed_max="30" normalize="false"/>
  <observation vehicles="5" features="presence x y vx vy" perception="200" see_behind="false">
    <range feature="x" min="-200" max="200"/>
    <range feature="y" min="-16" max="16"/>
    <range feature="vx" min="-80" max="80"/>
    <range feature="vy" min="-80" max="80"/>
  </observation>
  <actions target_speeds="20 25 30"/>
  <finetune held_out_lane="0"/>
</scenario>

# placeholder, replaced after the investigation
defaults:
  - synthetic
  - _self_
centring_weight: 1.0

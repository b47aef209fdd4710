# roadsim settings at the smoke scale
defaults:
  - default
  - _self_

# roadsim settings at the paper scale
defaults:
  - default
  - _self_

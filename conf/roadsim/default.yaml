# roadsim settings at the default (README main job) scale

"""Closed-loop evaluation (the simulate stage's library).

closedloop: the batched drive and the per-step / per-episode / per-condition tables;
worlds: the name -> backend table behind ``sim=`` (roadsim, replay, vista); spec: the WorldSpec a
backend yields; replay: recorded drives through view synthesis; vista_adapter: MIT VISTA 2
(optional); figures: activity and crash-likelihood PNGs.
"""

"""Metrics: tracking errors (PHC definitions, tracking.py). How deep the partners' bodies overlap is
reaction.humanoid.geometry.partner_overlap."""

"""Metrics: tracking errors (PHC definitions), motion features, ground and interpenetration."""

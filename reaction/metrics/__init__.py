"""Metrics as pure functions on motions or rollouts: tracking errors (PHC definitions, ``tracking``),
falls, jerk and errors to a reference (``motion``), ground distance, interpenetration, FVD and
diversity (``interaction``), the frozen motion feature encoder behind FVD (``features``), and the
zero-moment point against the support polygon (``balance``). How deep the partners' bodies overlap
during a clip is reaction.humanoid.geometry.partner_overlap."""

"""Stages 3 and 4: cages around convex pieces, mean value coordinates, learned deformation bases."""

FIT_ROUNDS = 6
"""Matching rounds of a coefficient fit (:func:`artiaug.deform.fit.solve_coefficients`), in training and sync."""

FIT_RIDGE = 1e-3
"""Ridge weight of a coefficient fit, a fraction of the normal matrix's mean diagonal."""

"""Stages 3 and 4: cages around convex pieces, mean value coordinates, learned deformation bases."""

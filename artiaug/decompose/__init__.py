"""Stage 2: convex pieces per link, and their correspondence across the objects of a group."""

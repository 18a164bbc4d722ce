"""Closed-loop simulation of the isolator: plant (spec §9), scenarios (Table 1), runner."""

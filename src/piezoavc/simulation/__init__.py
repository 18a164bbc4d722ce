"""Closed-loop simulation of the isolator: plant (docs §9), scenarios (Table 1), runner."""

"""Adaptive feedforward controllers: FxLMS (A1, A2) and the harmonic controller H (docs §10)."""

"""Per-autopilot rules: what each autopilot accepts and how the companion talks to it."""

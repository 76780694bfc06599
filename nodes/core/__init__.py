"""``core.*``: values, expressions, series, timers, printing and CSV logging (the engine's basics)."""

"""safemap-geo: robust camera-only vectorized HD-map construction (SafeMap on a MapTR-style learner)."""

__version__ = "0.1.0"

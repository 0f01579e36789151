"""Command-line entry points (thin Hydra mains): safemap-train, safemap-eval, safemap-report, demo."""

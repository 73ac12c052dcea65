"""One module per top-level `swarmpilot` command; each exposes register(subparsers)."""

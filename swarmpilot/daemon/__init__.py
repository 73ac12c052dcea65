"""swarmpilotd, the vehicle daemon."""

"""The ground-station and tools CLI (`swarmpilot`)."""

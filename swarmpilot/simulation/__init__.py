"""In-process closed-loop simulation: planner loop + follower plant, no MAVLink (`swarmpilot simulate`)."""

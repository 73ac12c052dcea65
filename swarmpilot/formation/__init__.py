"""Pure formation mathematics: shapes (p, q, h), leader path, follower states, migration."""

"""Per-object Kalman tracks (markers by id, blocks by gated association) and the world model."""

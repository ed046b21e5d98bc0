"""Per-object Kalman tracks (markers by id, blocks by gated association) and the world model.

Entry points: `manager.MarkerTracker` (update_frame / update_detections / update),
`manager.BlockTracker` fed by `block_measurement.block_measurement`, and
`world_model.build_world_model`. Plain data on the caller's clock: frames carry their
capture time. (No re-exports here: `roboeye --help` imports this package and must stay fast.)
"""

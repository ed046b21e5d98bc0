"""`roboeye run --record FILE.rrd`: a run logged for the Rerun viewer (the optional extra
`roboeye[rerun]`), on the daemon's clock, so a failed grasp can be replayed and looked at."""

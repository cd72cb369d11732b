"""What the algorithm scripts share and a reader of the method can skip, as CleanRL keeps its
`cleanrl_utils`: the expert-data contract, the run folder (checkpoints, resume, signals, logs, the NaN
guard), atomic file writes, and the report's tables and plots. Every line of the algorithm itself is in
the scripts."""

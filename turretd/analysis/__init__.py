"""Step tests and what is read from them: the offline step runner, metrics, reports, the paper's experiments."""

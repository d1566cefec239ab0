"""Layer 2: the instruction vocabulary and its contracts, the teachers (oracle, placebo, the multi-task coach model) in the loop, the model's training and the windows and data sets it learns from."""

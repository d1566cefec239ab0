"""Layer 2: the instruction vocabulary, the oracle teacher and the multi-task coach model."""

"""Networks: RelNet (the auxiliary relation classifier), implanting / hallucination, checkpoints."""

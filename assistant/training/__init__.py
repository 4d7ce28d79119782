"""Training: relation-pair datasets, the RelNet training loop and evaluation, the teacher field cache."""

"""The whole instruction pipeline: from text to a rated placement."""

"""From camera frames to what the networks and the placer use: boxes, attention masks, 3-D points."""

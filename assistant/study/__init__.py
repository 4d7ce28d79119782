"""User studies: raters, trials, replays and reports."""

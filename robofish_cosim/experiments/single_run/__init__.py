"""One scenario co-simulated (`robofish run`): the run, the controllers that act once a period
during it, what it warns about, and Ctrl-C handling."""

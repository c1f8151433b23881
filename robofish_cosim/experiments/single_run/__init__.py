"""One scenario co-simulated (`robofish run`): the run, the controllers that act once a period
during it, what it warns about, its summary and trace fields, and a built system reused for
the next run."""

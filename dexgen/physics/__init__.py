"""Physical grasp trials in MuJoCo: the trial model, the trials, the settle check of
stable poses."""

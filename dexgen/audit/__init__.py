"""The physics audit: analytic labels judged against MuJoCo trials, its pictures and
the label levers."""

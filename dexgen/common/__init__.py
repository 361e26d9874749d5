"""What every stage shares: the typed config loader, atomic files, progress,
worker pools, small statistics, SE(3)."""

"""Looking at episodes: rerun recordings and top-down videos, drawn from an episode's log."""

"""`labelbot replay`: the real service on a recorded bag (a composition root, like the demo)."""

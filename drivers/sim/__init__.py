"""The simulated robot world: scene, renderer, person, base and SLAM."""

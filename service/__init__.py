"""labelbot service: geometry, dataset, composition of drivers and dialog over zenoh."""

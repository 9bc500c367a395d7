"""One module per `labelbot` sub-command; each has `add_arguments(parser)` and `run(args) -> int`."""

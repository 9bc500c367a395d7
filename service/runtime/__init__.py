"""The running service: configuration, the labeling service's parts (inbox, dialog pump, capture and
scan schedule, writer thread), the node that composes drivers over zenoh, remote control, systemd."""

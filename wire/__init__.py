"""labelbot wire: the bottom layer. Message types and their CDR/JSON encodings, zenoh keys, the bus,
and the spatial maths (transforms, quaternions) that every other package shares.

Imports no other labelbot package (tests/test_layers.py)."""

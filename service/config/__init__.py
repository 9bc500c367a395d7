"""The configuration: every setting's declaration, its validation and defaults."""

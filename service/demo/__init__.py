"""`labelbot demo`: the real service against the simulated world, and the report against truth.
The only part of labelbot that imports labelbot.drivers.sim."""

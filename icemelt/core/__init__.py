"""The particle data and the machinery every physics pass shares: the particle fields
and kind constants (``state``), the step guard (``guard``), the neighbour grid and its
candidate lists (``neighbors``, ``candidates``), the time-step rules (``timestep``)
and the stage timers (``timing``). Imports only the configuration and the runtime."""

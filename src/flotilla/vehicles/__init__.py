"""Vehicle models. Each model is a set of pure ``@njit`` functions of one agent's arrays."""

"""Formation planning: virtual structure (eqs. 8-10, 17, 42-44) and artificial potential
fields for agent-agent and obstacle avoidance (eqs. 11-16, 45-47)."""

"""Backstepping control with a prescribed-performance funnel (eqs. 18-22, 48), finite-time
virtual control (eq. 21/49), Levant differentiator (eq. 23/51) and control law (eq. 26/50)."""

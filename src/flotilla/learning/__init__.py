"""Neural approximation of f(nu): RBF network (eq. 7) with the prediction-error composite
adaptive law (SPEM eq. 29/53, weight law eq. 30/54)."""

"""Shared test helpers: small problems and a central finite-difference directional derivative."""
import numpy as np


def central_difference(f, x, v, eps=1e-6):
    return (np.asarray(f(x + eps * v)) - np.asarray(f(x - eps * v))) / (2 * eps)

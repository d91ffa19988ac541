"""Compiled engines for campaigns: the project's laws (``companion.jit.law``) compiled by
numba into kernels, state in arrays. Needs the optional extra ``fast`` (numba)."""

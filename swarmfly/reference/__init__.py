"""Readable pure-NumPy references of the C++ core, in the paper's notation.

They are slow on purpose: one line per equation, used by the tests to check the C++
core and by readers to see what the core computes.
"""

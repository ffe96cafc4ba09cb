"""The blocks a user swaps (floor 3).

The paper's atan law (eqs 10-25), its sampled form and the gain bounds.
"""

"""Test-session settings.

``shiptrack run`` on the default ``auto`` engine starts a detached compiler
process when numba's cache is empty.  The suite compiles the kernels itself
(tests/test_fast.py), so it switches that off for every test and every
subprocess; tests/test_fast.py checks the behaviour with the switch removed.
"""

import os

os.environ["SHIPTRACK_NO_BACKGROUND_COMPILE"] = "1"

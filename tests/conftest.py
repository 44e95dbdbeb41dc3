"""Test-session settings.

Hypothesis draws fresh examples on every run, which is how it finds new edge cases on developers' machines.
CI (``.ci/run`` sets ``SKYLANE_HYPOTHESIS_PROFILE=ci``) derandomises it instead, so that a CI verdict is a
property of the commit and can be reproduced; run ``pytest --hypothesis-seed=N`` locally to explore further.
"""

import os

from hypothesis import settings

settings.register_profile("ci", derandomize=True, database=None, print_blob=True)
settings.load_profile(os.environ.get("SKYLANE_HYPOTHESIS_PROFILE", "default"))

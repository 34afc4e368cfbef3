"""Shared test set-up: hypothesis runs the same examples every time (a flaky test is a broken test)."""

from hypothesis import settings

settings.register_profile("fallin", derandomize=True, deadline=None, print_blob=True)
settings.load_profile("fallin")

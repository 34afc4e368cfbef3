"""fallin as a PettingZoo Parallel environment (the `[rl]` extra: pip install 'fallin[rl]').

    from fallin.env import parallel_env
    env = parallel_env("paper-a", profile="ideal", max_time=5.0)

Spaces, reward and termination are documented in `fallin.tools.experiments.pettingzoo_env`;
`env.layout.controller(policy)` is a policy written against the environment as a fallin controller.
"""

from __future__ import annotations

from typing import Any

try:
    from fallin.tools.experiments.pettingzoo_env import FallinParallelEnv, Layout, layout_of
except ImportError as error:  # pettingzoo or gymnasium missing
    raise ImportError(f"fallin.env needs the [rl] extra (pip install 'fallin[rl]'): {error}") from None

__all__ = ["FallinParallelEnv", "Layout", "layout_of", "parallel_env"]


def parallel_env(scenario: str = "paper-a", **options: Any) -> FallinParallelEnv:
    """The environment of `scenario` (a built-in name or a TOML path) with `fallin.load_scenario`'s overrides
    (`profile`, `robots`, `max_time`, `controller` is not used) and `time_cost` (reward per simulated second)."""
    return FallinParallelEnv(scenario, **options)

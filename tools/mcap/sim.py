"""`fallin sim --record`: the in-process run written as `fallin record` would write the same run over zenoh."""

from __future__ import annotations

import json
import os
from typing import Any

from fallin.agents import wire
from fallin.agents.controllers import registry as controllers
from fallin.agents.wire import Keys, WireError, WorldState
from fallin.tools.cli.errors import BadInput
from fallin.tools.mcap.writer import SIM_CLOCK, Recorder, run_metadata
from fallin.world.monitor import RunSummary
from fallin.world.scenario import drawing


def sim_time_ns(t: float) -> int:
    """A simulated time (s) as a log time (ns since the start of the run)."""
    return max(round(t * 1e9), 0)


class SimRecording:
    """Records `fallin.tools.experiments.inprocess.simulate` into `path`, as `fallin record` would record the same run
    over zenoh: pass `start` as simulate's `on_start` and `observe` among its observers, then `finish(report)`. Every
    message is `wire.encode`d on the keys of run `run`; the clock is simulated time. It writes a "started" event
    and the initial world state first, each tick's observations, commands and statuses (log time = the
    observations' time) and the world state after the tick, and a "finished" event carrying the summary at the
    end. It only reads what it is given; the "started" event carries the body footprint the scene draws."""

    def __init__(
        self,
        path: str | os.PathLike[str],
        run: str,
        scenario: Any,
        *,
        overwrite: bool = False,
        argv: list[str] | None = None,
    ) -> None:
        self.keys = Keys(run)
        self.path, self.overwrite = path, overwrite
        self.metadata = run_metadata(
            run,
            SIM_CLOCK,
            scenario=scenario.name,
            seed=scenario.seed,
            profile=scenario.profile.name,
            argv=argv,
            extra={
                "robots": str(scenario.n),
                "tick": repr(scenario.profile.world.tick),
                "params": json.dumps(wire.params_to_dict(scenario.profile.controller), separators=(",", ":")),
            },
        )
        self.recorder: Recorder | None = None  # opened by `start`, once the world is built
        self._status = controllers.get(scenario.profile.controller.name).status
        self._detail = {
            "scenario": scenario.name,
            "profile": scenario.profile.name,
            "seed": scenario.seed,
            **drawing(scenario),
        }
        self._last = 0

    def start(self, initial: WorldState) -> None:
        """Open the file; write the "started" event and the initial world state (the one simulate's own world
        starts from)."""
        try:
            self.recorder = Recorder(self.path, self.keys.run, self.metadata, overwrite=self.overwrite)
        except OSError as exc:
            raise BadInput(f"cannot record into {self.path}: {exc.strerror or exc}") from None
        started = wire.Event("started", tick=initial.tick, t=initial.t, detail=self._detail)
        self._last = sim_time_ns(initial.t)
        self.recorder.write(self.keys.world_events, wire.encode(started), self._last)
        self.recorder.write(self.keys.world_state, wire.encode(initial), self._last)

    def observe(self, observations, commands, memories, state) -> None:
        keys, write, status = self.keys, self.recorder.write, self._status
        for robot_id in sorted(observations):
            obs = observations[robot_id]
            write(keys.obs(robot_id), wire.encode(obs), sim_time_ns(obs.t))
        for robot_id in sorted(commands):
            when = sim_time_ns(observations[robot_id].t) if robot_id in observations else self._last
            write(keys.cmd(robot_id), wire.encode(commands[robot_id]), when)
        for robot_id in sorted(observations):
            if robot_id in memories:
                obs = observations[robot_id]
                write(keys.status(robot_id), wire.encode(status(memories[robot_id], obs.tick)), sim_time_ns(obs.t))
        self._last = sim_time_ns(state.t)
        write(keys.world_state, wire.encode(state), self._last)

    def finish(self, report: RunSummary | None) -> None:
        """Write the "finished" event (its detail the summary) and finalize the file (if `start` opened one)."""
        if self.recorder is None:
            return
        try:
            if report is not None:
                detail = wire.json_safe(report.to_dict())
                try:
                    payload = wire.encode(wire.Event("finished", tick=report.ticks, t=report.sim_time, detail=detail))
                except WireError:  # a summary the wire cannot carry: say so
                    payload = wire.encode(wire.Event("finished", tick=0, t=self._last / 1e9, detail={}))
                self.recorder.write(self.keys.world_events, payload, self._last)
        finally:
            self.recorder.close()

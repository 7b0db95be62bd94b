"""The composition root: every processor of a robot is built here, and nowhere else.

From the configuration and a few typed ``Options``, ``Pipeline`` builds the simulated world and the
four services (observer, estimator, verifier, adapter) for any robot, the same way for every
driver: the live services (``radrv <service>``), ``radrv evaluate``, ``radrv replay --check``, the
session generator and the tests. ``ClosedLoop`` is the one in-process session loop over them.

It is the one module that imports every service (no service imports another), above them and
below ``radrv.cli``; the library (``radrv.prism``, ``check``, ``param``, ``runtime``, ``record``)
never imports the services: what it needs of them (``replay --check`` re-runs the pipeline) it is
handed by a caller, from here. ``tests/test_layers.py`` holds that.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

import msgspec
from radrv.errors import RadrvError
from radrv.runtime import keys
from radrv.runtime.config import AdapterSection, Config
from radrv.runtime.processor import LocalBus, Processor, Topic

if TYPE_CHECKING:
    from radrv.ros2.codec import RosCodec
    from radrv.ros2.topics import TopicMap
    from radrv.ros2.types import RosTypes
    from radrv.runtime.instance import Instance
    from radrv.services.adapter.policy import AdapterLogic
    from radrv.services.bridge.logic import BridgeLogic
    from radrv.services.controller.lowlevel import EpisodeRecord, SimulatedController
    from radrv.services.controller.scenario import Scenario
    from radrv.services.estimator.bayes import EstimatorLogic
    from radrv.services.observer.tracker import ObserverLogic
    from radrv.services.oracle import ModeScore, OracleTimeline
    from radrv.services.verifier.logic import VerifierLogic
    from radrv.services.verifier.offload import ConfidenceProcess

WORLD = "controller"  # the simulated low-level controller and dressing world (a robot bridge on hardware)
PIPELINE = ("observer", "estimator", "verifier", "adapter")  # each publishes under its own stage name
SERVICES = (WORLD, *PIPELINE)  # data-flow order, the world first
BRIDGE = "bridge"  # a ROS 2 robot's topics <-> radrv's keys
# "oracle": the adaptive adapter fed the world's hidden truth instead of the verifier's verdicts
# (in-process only: ``radrv evaluate``)
Policy = Literal["adaptive", "fixed", "compliant", "none", "oracle"]
LogFn = Callable[..., None]


def _quiet(*_args: Any, **_kw: Any) -> None:
    pass


@dataclass(frozen=True)
class Options:
    """What a driver sets beyond the configuration; ``None`` keeps the configured value."""

    policy: Policy | None = None  # the adapter's policy instead of [adapter] policy
    abort: bool = True  # False: the adapter never aborts on a verdict ([adapter] abort_margins = {})
    artifact: str | None = None  # the verifier's requirements artifact instead of [verifier] artifact
    pinned: Mapping[str, Path] | None = None  # artifacts by role the verifier evaluates as they are
    confidences: bool = True  # False: the verifier computes no confidences nor gradients (nobody reads them)
    gradients: bool = True  # False: confidences without gradients (decisions read no gradient)
    live: bool = False  # the verifier's statistics go to a forked child (the service runner; replay --check)
    steal: bool = False  # a verifier waiting on its child computes the child's last queued work itself
    # a verifier's evaluators are compiled when it is made, not in its first verdict's latency
    # (False: on first use, for replay --check, whose read-ahead then reaches the child sooner)
    warm: bool = True
    conformance: bool = True  # the observer checks every step against the verified model
    scenario: str | Scenario | None = None  # the world's scenario instead of [simulation] scenario
    seed: int | None = None  # the world's seed instead of [simulation] seed
    rate_hz: float | None = None  # force samples per simulated second instead of [simulation]'s
    ros: bool = False  # the simulated robot speaks ROS 2 ([ros]), through the bridge
    speedup: float = 1.0  # simulated time per wall time (the bridge's skew bounds are in wall time)
    # the adapter configuration of the oracle that scores a closed loop (None: this configuration's),
    # so policies compared under different presets are scored against one oracle
    scored_by: AdapterSection | None = None


class Pipeline:
    """Builds processors for any robot; the verifier's artifacts are loaded once and shared."""

    names = PIPELINE  # what ``replay --check`` re-runs

    def __init__(self, cfg: Config, options: Options = Options(), log: LogFn = _quiet) -> None:
        if options.rate_hz is not None:
            if not options.rate_hz > 0:
                raise RadrvError("the force sample rate must be positive")
            cfg = msgspec.structs.replace(cfg, simulation=msgspec.structs.replace(
                cfg.simulation, force_rate_hz=options.rate_hz))
        self.cfg = cfg
        self.options = options
        self.log = log
        self._confidence: ConfidenceProcess | None = None  # the verifiers' shared child, when live
        self._warm = False  # a verifier has warmed the shared evaluators up
        self._verify = True  # the recording's artifacts are checked as they are read

    @classmethod
    def for_recording(cls, cfg: Config, pinned: Mapping[str, Path], topics: frozenset[Topic]) -> Pipeline:
        """The pipeline of a recording: its configuration, its own artifacts (by role) if it has any,
        and a conformance monitor if the recording has conformance violations (one made before
        there was a monitor has none, and its transitions all say they conform). The verifier's
        confidences are computed in a child, on another core, forked at once and as soon as they
        are known (and here, when the check would otherwise wait for them)."""
        pipeline = cls(cfg, Options(pinned=pinned or None, conformance=keys.CONFORMANCE in topics, live=True,
                                    steal=True, warm=False))
        if keys.ESTIMATE in topics and cfg.verifier.defer_confidence and cfg.verifier.confidence_samples > 0:
            pipeline.start_statistics()
        return pipeline

    def processor(self, name: str, robot: str, index: int = 0) -> Processor:
        """Service ``name``'s processor for ``robot``; ``index``: the robot's place in its process
        (the world's seed is the configured one plus it)."""
        if name == WORLD:
            seed = None if self.options.seed is None else self.options.seed + index
            return self.ros_robot(robot, seed) if self.options.ros else self.controller(robot, seed)
        build = {"observer": self.observer, "estimator": self.estimator, "verifier": self.verifier,
                 "adapter": self.adapter, BRIDGE: self.bridge}.get(name)
        if build is None:
            raise ValueError(f"no service {name!r} (known: {', '.join((*SERVICES, BRIDGE))})")
        return build(robot)

    def prepare(self) -> None:
        """Build once what every robot's processors share and would otherwise build on first use
        (artifacts loaded, evaluators compiled, the model instance): before forking workers, so
        each inherits it instead of spending a third of a second on it."""
        self.closed_loop("prepare").bus.close()

    def closed_loop(self, robot: str, seed: int | None = None, record: bool = False,
                    scored: bool = False, beliefs: Mapping[str, Any] | None = None) -> ClosedLoop:
        """The whole loop of one robot in-process; ``seed`` overrides the world's. ``scored``: an
        oracle rides along and scores the dressing time against its modes (``ClosedLoop.score``).
        ``beliefs``: a person's, from the end of an earlier session (an estimator's ``snapshot()``):
        the estimator goes on from them (``EstimatorLogic.carry_over``)."""
        from radrv.services.oracle import OracleTimeline, TruthVerifier

        world, observer = self.controller(robot, seed), self.observer(robot)
        estimator = self.estimator(robot, carry_over=beliefs is not None)
        if beliefs is not None:
            estimator.restore(dict(beliefs))
        if self.options.policy == "oracle":
            verifier: Processor = TruthVerifier(world, self._verifier_logic(), self.cfg.adapter)
        else:
            verifier = self.verifier(robot)
        processors = [world, observer, estimator, verifier, self.adapter(robot)]
        timeline = None
        if scored:
            reference = self.options.scored_by or self.cfg.adapter
            drift = world.scenario.drift
            timeline = OracleTimeline(TruthVerifier(world, self._verifier_logic(), reference), reference,
                                      drift[0].at_episode if drift else None)
            processors.append(timeline)
        return ClosedLoop(world, observer, estimator, processors, record, timeline)

    # -- one builder per service ----------------------------------------------------------------

    def controller(self, robot: str, seed: int | None = None) -> SimulatedController:
        from radrv.services.controller.lowlevel import SimulatedController

        return SimulatedController(robot, self.cfg.simulation, self.cfg.model, scenario=self.scenario,
                                   seed=seed if seed is not None else self.options.seed)

    def ros_robot(self, robot: str, seed: int | None = None) -> Processor:
        """The simulated robot speaking ROS 2 only, as [ros] says a robot does."""
        from radrv.services.controller.ros_robot import RosRobot

        try:
            return RosRobot(self.controller(robot, seed), self.codec("radrv_sim_robot"))
        except ValueError as err:
            raise RadrvError(str(err)) from err

    def bridge(self, robot: str) -> BridgeLogic:
        from radrv.services.bridge.logic import BridgeLogic

        zenoh, ros, scale = self.cfg.zenoh, self.cfg.ros, 1e9 * self.options.speedup
        nlu = None
        if ros.rasa_url:
            from radrv.runtime.rasa import RasaNlu

            nlu = RasaNlu(ros.rasa_url, ros.rasa_timeout_s).parse
        return BridgeLogic(robot, self.codec(ros.node),
                           (round(zenoh.max_ahead_s * scale), round(zenoh.max_behind_s * scale)), nlu)

    def codec(self, node: str) -> RosCodec:
        """[ros]'s codec for one ROS node (the topic map read once)."""
        from radrv.ros2.codec import codec_for

        return codec_for(self.cfg.ros, node, self._topic_map)

    @functools.cached_property
    def _topic_map(self) -> tuple[TopicMap, RosTypes]:
        from radrv.ros2.topics import load_topic_map

        return load_topic_map(self.cfg.ros.topic_map or None, self.cfg.ros.distro)

    @functools.cached_property
    def scenario(self) -> Scenario:
        from radrv.services.controller.scenario import Scenario, load_scenario

        given = self.options.scenario
        return given if isinstance(given, Scenario) else load_scenario(given or self.cfg.simulation.scenario)

    @functools.cached_property
    def instance(self) -> Instance:
        """The model instance the verifier checks, as observer, estimator and verifier use it."""
        from radrv.runtime.instance import instance_of

        return instance_of(self.cfg)

    def observer(self, robot: str) -> ObserverLogic:
        from radrv.runtime.conformance import ConformanceMonitor
        from radrv.services.observer.tracker import ObserverLogic

        monitor = ConformanceMonitor(self.instance.shape) if self.options.conformance else None
        return ObserverLogic(robot, self.cfg.observer, self.instance, monitor)

    def estimator(self, robot: str, carry_over: bool = False) -> EstimatorLogic:
        """``carry_over``: its state is a person's beliefs from session to session (``--user``)."""
        from radrv.services.estimator.bayes import EstimatorLogic

        return EstimatorLogic(robot, self.cfg.estimator, self.instance, carry_over)

    def user_beliefs(self, user: str) -> tuple[Path, dict[str, Any] | None]:
        """Where ``user``'s beliefs are kept (``[estimator] users_dir``) and what they are there
        (``None``: nothing yet), as an estimator's ``snapshot()``; only read. A bad user id or a file
        that does not restore is a one-line ``RadrvError``."""
        from radrv.runtime.service import restore_file
        from radrv.runtime.users import user_file

        path = user_file(self.cfg.estimator, user)
        estimator = self.estimator(user, carry_over=True)
        return path, estimator.snapshot() if restore_file(estimator, path) else None

    def adapter(self, robot: str) -> AdapterLogic:
        from radrv.services.adapter.policy import AdapterLogic

        section = self.cfg.adapter
        if self.options.policy is not None:
            policy = "adaptive" if self.options.policy == "oracle" else self.options.policy
            section = msgspec.structs.replace(section, policy=policy)
        if not self.options.abort:
            section = msgspec.structs.replace(section, abort_margins={})
        return AdapterLogic(robot, section)

    def verifier(self, robot: str) -> VerifierLogic:
        logic = self._verifier_logic()
        in_child = self.options.live and logic.settings.defer_confidence and logic.settings.statistics
        if self.options.warm and not self._warm:  # the artifacts' evaluators, shared by every verifier
            logic.warm_up(statistics=not in_child)  # the child builds the statistics' evaluator
            self._warm = True
        if in_child:
            from radrv.services.verifier.offload import ConfidenceProcess

            # forked once, warmed up and before the runner opens its Zenoh session (or before
            # anything is built: ``start_statistics``); its statistics depend on the estimate
            # only, so every robot of the process shares it
            if self._confidence is None or self._confidence.closed:
                self._confidence = ConfidenceProcess(logic, steal=self.options.steal)
            else:
                self._confidence.share(logic if self.options.steal else None)
            logic.statistics_backend = self._confidence
        return logic

    def start_statistics(self) -> None:
        """Fork the verifiers' confidence child now, before anything is built: it loads and
        compiles its own evaluators on the other core while this process builds the rest (a
        check's verifier then need not wait for it to catch up)."""
        import radrv.param.artifact
        import radrv.param.vectorised
        import radrv.services.verifier.logic  # noqa: F401  (imported once, before the fork: both need them)
        from radrv.services.verifier.offload import ConfidenceProcess

        self._confidence = ConfidenceProcess.building(self._statistics_logic)

    def _statistics_logic(self) -> VerifierLogic:
        """The confidence child's logic: the recording's artifacts read without verifying them a
        second time (this process verifies the same files as its verifier is made, before it asks
        the child anything)."""
        self._verify = False
        return self._verifier_logic()

    def _verifier_logic(self) -> VerifierLogic:
        from radrv.services.verifier.logic import VerifierLogic, settings_from

        main, what_if, info = self._evaluators
        settings = settings_from(self.cfg.verifier, self.instance.decision,
                                 self.cfg.adapter.min_mitigation_success)
        settings = dataclasses.replace(settings, statistics=self.options.confidences,
                                       gradients=self.options.gradients)
        return VerifierLogic(main, settings, what_if=what_if, artifact_info=info, offloaded=self.options.live)

    @functools.cached_property
    def _evaluators(self) -> tuple[Any, Any | None, dict[str, Any]]:
        """(requirements, what-if or None, where they came from), loaded or compiled once."""
        from radrv.param.artifact import load_artifact
        from radrv.runtime.artifact_source import verifier_artifacts
        from radrv.services.verifier.logic import ArtifactEvaluator

        pinned = self.options.pinned
        if pinned:
            loaded = {}
            for role, path in pinned.items():
                try:
                    loaded[role] = load_artifact(str(path), verify=self._verify)
                except RadrvError as err:
                    raise RadrvError(f"the recording's {role} artifact cannot be read by this radrv "
                                     f"({err.message}); record the session again (tests/data/sessions: "
                                     "scripts/make_sessions.py)") from err
            if "requirements" not in loaded:
                raise RadrvError("the recording carries a what-if artifact but no requirements artifact")
            main, what_if = loaded["requirements"], loaded.get("what_if")
            info: dict[str, Any] = {role: {"source": "recording", "path": str(path)}
                                    for role, path in pinned.items()}
        else:
            cfg = self.cfg
            if self.options.artifact:
                cfg = msgspec.structs.replace(cfg, verifier=msgspec.structs.replace(
                    cfg.verifier, artifact=self.options.artifact))
            main, what_if, info = verifier_artifacts(cfg, self.log)
        return ArtifactEvaluator(main), ArtifactEvaluator(what_if) if what_if is not None else None, info


class ClosedLoop:
    """One robot's world and services on a ``LocalBus`` in virtual time, ticked at the world's force
    sample period: no network, no clock, the same messages for the same configuration and seed."""

    def __init__(self, world: SimulatedController, observer: ObserverLogic, estimator: EstimatorLogic,
                 processors: list[Processor], record: bool, timeline: OracleTimeline | None = None) -> None:
        self.world = world
        self.observer = observer
        self.estimator = estimator  # the session's learner (its final estimates, for calibration)
        self.timeline = timeline
        self.bus = LocalBus(processors, record=record)
        self.period_ns = world.period_ns  # one step per force sample, on the world's own grid
        self.steps = 0

    def finished(self) -> list[EpisodeRecord]:
        """The world's records of the dressing attempts that are over (arrived at home)."""
        return [r for r in self.world.records if r.end_s is not None]

    def run(self, episodes: int, on_step: Callable[[int], None] | None = None) -> list[EpisodeRecord]:
        """Tick until ``episodes`` attempts are over, or a generous time cap (every attempt at
        compliant speed with long mitigations, plus home waits); the records of those that finished.
        ``on_step(now_ns)`` after every tick (the session generator writes ``bus.log`` out there)."""
        world = self.world
        cap_s = episodes * (world.segments * world.scenario.segment_s / world.cfg.compliant_speed * 3
                            + 10 * world.cfg.max_mitigation_s)
        max_steps = math.ceil(cap_s * 1e9 / self.period_ns)
        records = world.records  # attempts end in order: the ``episodes``-th is the last to end
        done = lambda: len(records) >= episodes and records[episodes - 1].end_s is not None  # noqa: E731
        bus = self.bus
        if self.steps == 0:
            # the services start before the robot, downstream first (as `radrv up` starts them):
            # each one's first tick (the adapter's "compliant until the first verification", the
            # estimator's priors) comes before the world's first sample, as it does live
            for proc in reversed(bus.processors):
                if proc is not world:
                    bus.publish(proc.tick(0))
        if on_step is None and not bus.recording and bus.subscribers(keys.WRENCH) == [self.observer]:
            self.steps = self._run_direct(done, max_steps)
        else:
            self.steps = bus.run(self.period_ns, done, max_steps, on_step)
        return self.finished()[:episodes]

    def _run_direct(self, done: Callable[[], bool], max_steps: int) -> int:
        """``bus.run``, the same messages in the same order, with the world's plain samples handed
        to the observer directly (``SimulatedController.advance``), the other processors ticked
        at their steps in between: those samples need no tick, no Wrench and no delivery of their
        own. Only for a loop nobody records and where the observer alone takes the force."""
        bus, world, period = self.bus, self.world, self.period_ns
        force, until = self.observer.force_sample, round((max_steps - 1) * period)
        others = functools.partial(bus.tick, besides=world)  # when they are next due, None if they published
        k = 0
        while k < max_steps and not done():
            if k:
                out = world.advance(until, force, bus.hand, bus.next_tick(world), others)
                j = world.samples  # its last sample, taken at step j (the grid is the same)
                if out is not None:  # what sample j made, then the others due at step j
                    bus.publish(out)
                    others(round(j * period))
                if j >= k:  # it took steps k..j
                    k = j + 1
                    continue
            bus.tick(round(k * period))  # a sample that is not plain
            k += 1
        return k

    @property
    def seconds(self) -> float:
        """Virtual time run so far."""
        return self.steps * self.period_ns / 1e9

    def score(self) -> ModeScore:
        """The dressing time against the oracle's modes, so far (a loop made ``scored``)."""
        assert self.timeline is not None, "a closed loop made without scored=True"
        return self.timeline.score(self.world.now_ns)

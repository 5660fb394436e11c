"""The simulator's node graph in one process, without a launch system (tests, demo).

:func:`run_graph` builds ``truck_plant`` and ``brake_controller`` (and optionally ``ekf_observer``,
``stability_controller`` and ``mcap_recorder``) in one rclpy Context on one executor,
joined by a private python-can ``virtual`` bus without receive threads (a send wakes the receiving
node through the executor; the brake node answers within the plant's send), runs the scenario in lockstep to its end and returns
the plant's :class:`~sim_nodes.simulation.SimResult` summary plus what the observer published on
``/jackknife/warning``.

The brake node is configured from the scenario (brakes, ABS modes, vehicle), so the graph runs the
same rig as :func:`sim_nodes.simulation.simulate`. The observer steps on every IMU message with the
message stamp as frame time (``trigger: imu``) under ``use_sim_time``, so its output is tied to
simulation time, not to how fast the graph runs.

The executor (``executor='auto'``) is rclpy's ``EventsExecutor`` unless the graph records: it
dispatches each message in publishing order without rebuilding a wait set of every node's
entities per wake-up, which was a quarter of the graph's CPU per period under the
``SingleThreadedExecutor``. With ``mcap_recorder`` it is the single-threaded one: the recorder's
subscriptions take the message info (the publisher's timestamp for the bag), and the events
executor of these wheels fails on such a callback (``SystemError: null argument to internal
routine``). Both give the same run: nothing in the lockstep chain waits on a timer, and a wake-up
is queued behind the messages published before it. (Of the node processes only ``ekf_observer``
spins the events executor: :func:`jackknife_ros.nodes.plumbing.run`.)
"""
from __future__ import annotations

import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping

import rclpy
from rclpy.context import Context
from rclpy.executors import Executor, SingleThreadedExecutor
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter

from jackknife_ros import ros_messages as rm
from jackknife_ros.nodes.plumbing import QUIET_SUBSCRIPTION
from sim_nodes.nodes.brake_controller import BrakeControllerNode
from sim_nodes.nodes.truck_plant import DEFAULT_SCENARIO, TruckPlantNode
from sim_nodes.scenarios import get_scenario


@dataclass(frozen=True)
class WarningSample:
    """One ``/jackknife/warning`` message: simulation time (s), level name, lead-time estimate (s)."""

    t: float
    warning: str          # OK / CAUTION / WARNING
    level: str            # diagnostic level name (OK, WARN, ERROR, STALE)
    time_to_limit: float


@dataclass
class GraphResult:
    """What a graph run produced."""

    summary: dict[str, Any]
    warnings: list[WarningSample] = field(default_factory=list)
    brake_link: dict[str, Any] = field(default_factory=dict)
    observer_steps: int = 0
    #: With the stability controller: what it did (:meth:`InterventionLog.as_dict`) and the brake
    #: arbitration's periods under a valid request and receiver counts.
    mitigation: dict[str, Any] = field(default_factory=dict)
    wall_time: float = 0.0
    bag: Path | None = None

    def first(self, warning: str) -> float | None:
        """Simulation time of the first warning of this level (``'CAUTION'``/``'WARNING'``), or None."""
        return next((w.t for w in self.warnings if w.warning == warning), None)


#: The executors :func:`run_graph` can spin the graph on.
EXECUTORS: dict[str, Callable[..., Executor]] = {'events': EventsExecutor, 'single_threaded': SingleThreadedExecutor}


def _params(d: Mapping[str, Any]) -> list[Parameter]:
    return [Parameter(k, value=v) for k, v in d.items()]


def run_graph(scenario: str = DEFAULT_SCENARIO, seed: int = 0, *, observer: bool = False,
              mitigation: bool = False, record_to: str | Path | None = None, duration: float = 0.0,
              plant_params: Mapping[str, Any] | None = None,
              brake_params: Mapping[str, Any] | None = None,
              observer_params: Mapping[str, Any] | None = None,
              recorder_params: Mapping[str, Any] | None = None,
              stability_params: Mapping[str, Any] | None = None,
              context: Context | None = None, domain_id: int | None = None,
              timeout: float = 300.0, executor: str = 'auto') -> GraphResult:
    """Run ``scenario`` through the node graph in lockstep and return its outcome.

    :param observer: add ``ekf_observer`` (vehicle = the scenario's) and collect its warnings.
    :param mitigation: add ``stability_controller`` (implies ``observer``): the warning acts through
        the brakes over the graph's CAN bus, as ``simulate(..., intervention=StabilityIntervention())``.
    :param record_to: add ``mcap_recorder`` writing this bag directory (must not exist).
    :param recorder_params: extra ``mcap_recorder`` parameters (e.g. ``use_sim_time: True`` to log
        in simulation time, so that ``bag_player``'s ``/clock`` replays simulation time).
    :param duration: s, 0 = the scenario's.
    :param context: an initialised rclpy Context to use (left initialised); ``None`` = a private
        one on ``domain_id``, shut down on return.
    :param timeout: wall s; the run is stopped (end_reason ``interrupted``) if it takes longer.
    :param executor: ``'auto'``, ``'events'`` or ``'single_threaded'`` (module docstring).
    """
    if executor == 'auto':
        executor = 'events' if record_to is None else 'single_threaded'
    if executor not in EXECUTORS:
        raise ValueError(f'executor must be auto or one of {", ".join(EXECUTORS)}, got {executor!r}')
    sc = get_scenario(scenario)
    own = context is None
    ctx = context or Context()
    if own:
        rclpy.init(context=ctx, domain_id=domain_id)
    channel = f'graph-{uuid.uuid4().hex}'
    nodes: list[Node] = []
    spinner: Executor | None = None
    t0 = time.monotonic()
    try:
        bp = {'brakes': sc.brakes, 'tractor_abs': sc.tractor_abs, 'trailer_abs': sc.trailer_abs,
              'vehicle': sc.vehicle, 'can_interface': 'virtual', 'can_channel': channel,
              **(brake_params or {})}
        brake = BrakeControllerNode(context=ctx, parameter_overrides=_params(bp))
        nodes.append(brake)
        # In one process on one executor a brake answer can only be late because the machine is busy:
        # wait for it (a timeout would hold the last torque and make the run depend on the load).
        pp = {'scenario': scenario, 'seed': seed, 'timing_mode': 'lockstep', 'can_interface': 'virtual',
              'can_channel': channel, 'duration': float(duration), 'lockstep_timeout': 30.0,
              **(plant_params or {})}
        warnings: list[WarningSample] = []
        obs = None
        if observer or mitigation:
            from jackknife_ros.nodes.ekf_observer import EkfObserverNode
            op = {'vehicle': sc.vehicle, 'trigger': 'imu', 'use_sim_time': True, **(observer_params or {})}
            obs = EkfObserverNode(context=ctx, parameter_overrides=_params(op))
            nodes.append(obs)
            listener = Node('graph_warning_listener', context=ctx)
            nodes.append(listener)

            def on_warning(msg: Any) -> None:
                rep = rm.parse_warning(msg)
                warnings.append(WarningSample(rep.t, rep.warning.name, rep.level.name, rep.time_to_limit))
            listener.create_subscription(rm.DiagnosticArray, rm.WARNING_TOPIC, on_warning, rm.WARNING_QOS,
                                         event_callbacks=QUIET_SUBSCRIPTION)
        stab = None
        if mitigation:
            from jackknife_ros.nodes.stability_controller import StabilityControllerNode
            sp = {'vehicle': sc.vehicle, 'can_interface': 'virtual', 'can_channel': channel, 'use_sim_time': True,
                  **(stability_params or {})}
            stab = StabilityControllerNode(context=ctx, parameter_overrides=_params(sp))
            nodes.append(stab)
        if record_to is not None:
            from jackknife_ros.nodes.mcap_recorder import McapRecorder
            rec = McapRecorder(context=ctx, parameter_overrides=_params(
                {'output': str(record_to), **(recorder_params or {})}))
            nodes.append(rec)
        # Subscribers first so the plant's first messages find them; the plant waits start_delay.
        plant = TruckPlantNode(context=ctx, parameter_overrides=_params(pp))
        nodes.append(plant)
        spinner = EXECUTORS[executor](context=ctx)
        for n in nodes:
            spinner.add_node(n)
        while not plant.done and time.monotonic() - t0 < timeout:
            spinner.spin_once(timeout_sec=0.1)
        if not plant.done:
            plant.get_logger().error(f'graph run timed out after {timeout:g} s')
            plant.result = plant.run.finish()
        # Let the last messages reach the observer / recorder.
        end = time.monotonic() + 0.3
        while time.monotonic() < end:
            spinner.spin_once(timeout_sec=0.02)
        result = plant.result
        mit: dict[str, Any] = {}
        if stab is not None:
            mit = stab.controller.log.as_dict(period=0.01)
            if brake.arbitration is not None:
                mit.update(brake_periods_limited=brake.arbitration.periods_intervening,
                           receiver=dict(brake.arbitration.receiver.counts))
        return GraphResult(summary=result.summary, warnings=warnings, mitigation=mit,
                           brake_link=brake.link.summary(), observer_steps=obs.steps if obs else 0,
                           wall_time=time.monotonic() - t0,
                           bag=Path(record_to) if record_to is not None else None)
    finally:
        for n in reversed(nodes):
            if spinner is not None:
                spinner.remove_node(n)
            n.destroy_node()
        if spinner is not None:
            spinner.shutdown()
        if own and ctx.ok():
            rclpy.shutdown(context=ctx)

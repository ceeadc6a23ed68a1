"""The ground graph behind ``bridge_node``, as processes: its parameters and the arming call.

Shared by the flights through cflib (the virtual Crazyflie's model or SITL firmware) and the
SITL benchmark with the graph running: ``mocap_node``, ``accel_estimator_node``,
``feedforward_node`` and optionally ``l1_node``, each on sim time (``/clock`` of the virtual
Crazyflie), and a ground-station's arming through the bridge's ``arm`` service.
"""
from __future__ import annotations

from rclpy.node import Node
from std_srvs.srv import SetBool

from aerial_manipulator.harness.procs import ProcessError, ProcessGroup, wait_until
from aerial_manipulator.nodes.bridge_node import NO_ANSWER

#: The ground nodes behind the bridge, in start order (``l1_node`` only when asked).
GROUND_NODES = ('mocap_node', 'accel_estimator_node', 'feedforward_node', 'l1_node')


def ground_params(feedforward: str, l1: bool, l1_params: dict | None = None
                  ) -> dict[str, dict]:
    """Executable → ``-p`` parameters of the ground nodes: all on sim time,
    ``feedforward_node`` in mode ``feedforward`` (off | static | full), ``l1_node`` (when
    ``l1``) with ``l1_params`` (e.g. its filter behind the bridge)."""
    common = {'use_sim_time': True}
    out = {'mocap_node': dict(common), 'accel_estimator_node': dict(common),
           'feedforward_node': {**common, 'mode': feedforward}}
    if l1:
        out['l1_node'] = {**common, **(l1_params or {})}
    return out


def arm(probe: Node, spin, group: ProcessGroup, on: bool = True, *, attempts: int = 3) -> str:
    """Arm (or disarm) through the bridge's ``arm`` service (the supervisor's arming
    request), spinning ``probe``'s executor with ``spin(dt)``; the bridge's reply message.

    A request the vehicle did not answer (``bridge_node.NO_ANSWER``) is sent again, ``attempts`` in
    all, as a ground station does over a link that drops datagrams; a refusal with a reason
    raises :class:`ProcessError` at once, and so does the last unanswered attempt."""
    client = probe.create_client(SetBool, 'arm')
    wait_until(client.service_is_ready, spin=spin, timeout_s=30.0, what='the arm service',
               group=group)
    for attempt in range(1, attempts + 1):
        future = client.call_async(SetBool.Request(data=on))
        wait_until(future.done, spin=spin, timeout_s=15.0, what='arming', group=group)
        reply = future.result()
        if reply.success:
            return reply.message
        if reply.message != NO_ANSWER or attempt == attempts:
            break
    raise ProcessError(f'arm({on}) refused: {reply.message}'
                       + (f' ({attempts} attempts)' if reply.message == NO_ANSWER else ''))

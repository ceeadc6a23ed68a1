"""``am_param``: a running node's parameters from the command line, like ``ros2 param``.

    am_param list NODE                  # names (sorted), one a line
    am_param get  NODE NAME             # the value
    am_param set  NODE NAME VALUE       # VALUE read as YAML: 0.5, 3, true, text, [1, 2]
    am_param dump NODE                  # a --params-file YAML of every parameter
    am_param --wait 2 list NODE         # wait 2 s (default 10) for the node's services

NODE is the node's fully qualified name (``/cf1/mocap_node``; a missing leading ``/`` is
added). It talks to the node's standard parameter services (``<node>/list_parameters``,
``get_parameters``, ``set_parameters``), which every rclpy node serves, so it needs no
``ros2`` CLI. Exit codes: 0 done; 1 the node refused a value (its reason is printed, e.g.
``out of range [0.05, 60.0]``), has no such parameter, or did not answer; 2 bad usage.
Honours ``ROS_DOMAIN_ID`` and ``--ros-args`` after the command.
"""
from __future__ import annotations

import argparse
import os
import sys

import yaml

from aerial_manipulator.dds import apply_dds_defaults

EXIT_FAILED = 1
SERVICE_WAIT_S = 10.0


class ParamError(Exception):
    """What went wrong, for one line on stderr (exit 1)."""


def parse_value(text: str):
    """VALUE as ``ros2 param set`` reads it: a YAML scalar or a flat list."""
    try:
        value = yaml.safe_load(text)
    except yaml.YAMLError:
        return text
    return text if value is None else value


def _client(node, srv_type, fqn: str, name: str, wait_s: float):
    import rclpy
    cli = node.create_client(srv_type, f'{fqn}/{name}')
    if not cli.wait_for_service(timeout_sec=wait_s):
        raise ParamError(f'node {fqn}: no {name} service within {wait_s:g} s (is it '
                         f'running, on ROS_DOMAIN_ID={os.environ.get("ROS_DOMAIN_ID", "0")}?)')
    return cli, rclpy


def call(node, srv_type, fqn: str, name: str, request, *, attempts: int = 3,
         timeout_s: float = 3.0, wait_s: float = SERVICE_WAIT_S):
    """The answer of ``fqn``'s ``name`` service (waited for ``wait_s`` s); the request is
    sent again when no answer comes (a server seen before its reply path matched answers
    into the void)."""
    cli, rclpy = _client(node, srv_type, fqn, name, wait_s)
    for _ in range(attempts):
        fut = cli.call_async(request)
        rclpy.spin_until_future_complete(node, fut, timeout_sec=timeout_s)
        if fut.done():
            return fut.result()
        cli.remove_pending_request(fut)
    raise ParamError(f'node {fqn}: {name} did not answer')


def list_names(node, fqn: str, wait_s: float = SERVICE_WAIT_S) -> list[str]:
    from rcl_interfaces.srv import ListParameters
    return sorted(call(node, ListParameters, fqn, 'list_parameters',
                       ListParameters.Request(), wait_s=wait_s).result.names)


def get_values(node, fqn: str, names: list[str], wait_s: float = SERVICE_WAIT_S) -> dict:
    from rcl_interfaces.msg import ParameterType
    from rcl_interfaces.srv import GetParameters
    from rclpy.parameter import parameter_value_to_python
    values = call(node, GetParameters, fqn, 'get_parameters',
                  GetParameters.Request(names=names), wait_s=wait_s).values
    if len(values) != len(names):        # rclpy answers nothing when one is undeclared
        raise ParamError(f'node {fqn}: no parameter {names[0]!r}' if len(names) == 1 else
                         f'node {fqn}: not all of {names} are parameters')
    out = {}
    for n, v in zip(names, values):
        if v.type == ParameterType.PARAMETER_NOT_SET:
            raise ParamError(f'node {fqn}: no parameter {n!r}')
        out[n] = parameter_value_to_python(v)
    return out


def set_value(node, fqn: str, name: str, value, wait_s: float = SERVICE_WAIT_S) -> None:
    from rcl_interfaces.srv import SetParameters
    from rclpy.parameter import Parameter
    try:
        p = Parameter(name, value=value).to_parameter_msg()
    except (TypeError, ValueError) as exc:
        raise ParamError(f'{name}: {value!r} is not a parameter value ({exc})') from None
    result = call(node, SetParameters, fqn, 'set_parameters',
                  SetParameters.Request(parameters=[p]), wait_s=wait_s).results[0]
    if not result.successful:
        raise ParamError(f'node {fqn} refused {name}={value!r}: {result.reason or "no reason"}')


def dump(node, fqn: str, wait_s: float = SERVICE_WAIT_S) -> str:
    """A params file: ``<fqn>: ros__parameters: {...}`` (nested by dotted names)."""
    values = get_values(node, fqn, list_names(node, fqn, wait_s), wait_s)
    tree: dict = {}
    for name, value in values.items():
        *parents, leaf = name.split('.')
        d = tree
        for part in parents:
            d = d.setdefault(part, {})
        d[leaf] = list(value) if isinstance(value, (list, tuple)) else value
    return yaml.safe_dump({fqn: {'ros__parameters': tree}}, sort_keys=True)


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog='am_param', description=__doc__.split('\n\n')[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument('--wait', type=float, default=SERVICE_WAIT_S, metavar='S',
                    help=f"seconds to wait for the node's services (default {SERVICE_WAIT_S:g})")
    ap.add_argument('verb', choices=('list', 'get', 'set', 'dump'))
    ap.add_argument('node', help='fully qualified node name, e.g. /cf1/mocap_node')
    ap.add_argument('name', nargs='?')
    ap.add_argument('value', nargs='?')
    return ap


def run(verb: str, fqn: str, name: str | None, value: str | None, *,
        wait_s: float = SERVICE_WAIT_S) -> str:
    """The text ``am_param verb`` prints (raises ParamError); ``wait_s``: how long to wait
    for the node's services, s."""
    import rclpy
    node = rclpy.create_node(f'am_param_{os.getpid()}')
    try:
        if verb == 'list':
            return '\n'.join(list_names(node, fqn, wait_s))
        if verb == 'get':
            return str(get_values(node, fqn, [name], wait_s)[name])
        if verb == 'set':
            set_value(node, fqn, name, parse_value(value), wait_s)
            return f'{name} = {get_values(node, fqn, [name], wait_s)[name]}'
        return dump(node, fqn, wait_s).rstrip('\n')
    finally:
        node.destroy_node()


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    ros_args = argv[argv.index('--ros-args'):] if '--ros-args' in argv else []
    args = _parser().parse_args(argv[:len(argv) - len(ros_args)])
    need = {'list': 0, 'dump': 0, 'get': 1, 'set': 2}[args.verb]
    given = sum(x is not None for x in (args.name, args.value))
    if given != need:
        _parser().error(f'{args.verb} takes {need} argument(s) after NODE, got {given}')
    if not 0.0 < args.wait <= 3600.0:
        _parser().error(f'--wait must be in (0, 3600] s, got {args.wait:g}')
    fqn = args.node if args.node.startswith('/') else '/' + args.node
    import rclpy
    apply_dds_defaults()
    rclpy.init(args=['am_param', *ros_args])
    try:
        print(run(args.verb, fqn, args.name, args.value, wait_s=args.wait), flush=True)
        return 0
    except ParamError as exc:
        print(f'am_param: {exc}', file=sys.stderr, flush=True)
        return EXIT_FAILED
    finally:
        rclpy.try_shutdown()


if __name__ == '__main__':
    sys.exit(main())

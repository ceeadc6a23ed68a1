"""First contact with a vehicle, said once and clearly (ROS-free).

What a new user meets first: a URI typed wrong, no Crazyradio plugged in (or not allowed to
open it), a vehicle that does not answer, a firmware without this package's app. cflib
reports each as an exception text with a stack (logged by its own loggers on every retry),
or as "No driver found or malformed URI" forever. Here:

* :func:`uri_problem`: a malformed URI is refused before anything starts (the bridge exits);
  the forms are ``radio://DONGLE/CHANNEL/RATE[/ADDRESS]`` (channel 0–125, rate 250K, 1M or
  2M, address up to 10 hex digits), ``usb://N`` and ``udp://HOST:PORT``.
* :func:`classify`: a failed connection's cflib text → a kind (``no_dongle``,
  ``usb_permission``, ``no_answer``, ``app_missing``, ``app_version``, ``other``) and one line
  saying what, why and what to do.
* :class:`FirstContact`: counts each kind and gives the line only when the kind changes.
* :func:`app_version_problem`: the vehicle's ``amapp.version`` param against
  :data:`~aerial_manipulator.crazyflie.appchannel_packet.VERSION` (absent: the stock
  firmware, or one built without the app).
* :func:`quiet_cflib`: cflib's loggers stop printing stacks on the console (their text still
  reaches :func:`classify` through the connection-failed callback).
"""
from __future__ import annotations

import logging
import re
import time
from collections import Counter

from aerial_manipulator.crazyflie.appchannel_packet import VERSION

APP_VERSION_PARAM = 'amapp.version'
_RADIO = re.compile(r'^radio://(?P<dongle>[0-9A-Fa-f]+)/(?P<channel>\d+)/(?P<rate>250K|1M|2M)'
                    r'(/(?P<address>[0-9A-Fa-f]{1,10}))?(\?.*)?$')
_USB = re.compile(r'^usb://\d+$')
_UDP = re.compile(r'^udp://[^:/\s]+:(?P<port>\d+)$')
FORMS = 'radio://0/80/2M/E7E7E7E7E7, usb://0 or udp://HOST:PORT'


def uri_problem(uri: str) -> str | None:
    """Why ``uri`` is not a Crazyflie URI this bridge can open, or None."""
    m = _RADIO.match(uri)
    if m:
        if int(m['channel']) > 125:
            return f'uri {uri!r}: radio channel {m["channel"]} is not in 0–125'
        return None
    if _USB.match(uri):
        return None
    m = _UDP.match(uri)
    if m:
        return None if 0 < int(m['port']) < 65536 else f'uri {uri!r}: port not in 1–65535'
    return f'uri {uri!r} is malformed: expected {FORMS}'


def _radio_hint(uri: str) -> str:
    m = _RADIO.match(uri)
    if not m:
        return 'is it powered and in range?'
    addr = m['address'] or 'E7E7E7E7E7'
    return (f'is it powered, in range, and set to channel {m["channel"]}, rate {m["rate"]}, '
            f'address {addr.upper()} (cfclient: Connect > Configure 2.x)?')


def classify(uri: str, detail: str) -> tuple[str, str]:
    """(kind, one line: what, why, what to do) of a failed connection's ``detail``."""
    d = detail or 'no reason given'
    low = d.lower()
    if 'cannot find a crazyradio' in low or 'cannot find radio with serial' in low:
        return 'no_dongle', (f'{uri}: no Crazyradio found ({d.splitlines()[0]}): plug the '
                             'Crazyradio in; if it is plugged in, install the udev rule of '
                             'docs/hardware.md and re-plug it')
    if 'access denied' in low or 'permission' in low or 'errno 13' in low:
        return 'usb_permission', (f'{uri}: the USB device may not be opened by this user '
                                  f'({d.splitlines()[0]}): install the udev rule of '
                                  'docs/hardware.md and re-plug it')
    if APP_VERSION_PARAM in d and 'absent' in low:
        return 'app_missing', (f'{uri}: the firmware has no aerial_manipulator app (no '
                               f'parameter {APP_VERSION_PARAM}): flash the app of firmware/ '
                               '(docs/hardware.md)')
    if APP_VERSION_PARAM in d:
        return 'app_version', (f'{uri}: {d}: flash the app of this package version '
                               '(docs/hardware.md)')
    if ('no answer' in low or 'too many packets lost' in low or 'no toc' in low
            or 'timed out' in low or 'timeout' in low):
        return 'no_answer', f'{uri}: the vehicle does not answer ({d}): {_radio_hint(uri)}'
    return 'other', f'{uri}: connection failed ({d.splitlines()[0]})'


class FirstContact:
    """Counts of each failure kind; :meth:`failed` gives a line only when the kind changed."""

    def __init__(self, uri: str) -> None:
        self.uri = uri
        self.counts: Counter[str] = Counter()
        self.kind = ''

    def failed(self, detail: str) -> str | None:
        kind, line = classify(self.uri, detail)
        self.counts[kind] += 1
        if kind == self.kind:
            return None
        self.kind = kind
        return line

    def connected(self) -> None:
        self.kind = ''


def app_version_problem(cf, *, expected: int = VERSION, timeout_s: float = 5.0) -> str:
    """'' if the connected cflib Crazyflie ``cf`` runs the app version ``expected``; else why.

    Called once the TOCs are in (cflib's ``connected``); waits up to ``timeout_s`` for cflib
    to have read the parameter values."""
    if cf.param.toc.get_element_by_complete_name(APP_VERSION_PARAM) is None:
        return f'parameter {APP_VERSION_PARAM} absent'
    end = time.monotonic() + timeout_s
    while not cf.param.is_updated:
        if time.monotonic() > end:
            return f'parameter {APP_VERSION_PARAM}: no value within {timeout_s:g} s (no answer)'
        time.sleep(0.01)
    group, name = APP_VERSION_PARAM.split('.')
    got = int(float(cf.param.values[group][name]))
    if got != expected:
        return f'parameter {APP_VERSION_PARAM} is {got}, this package speaks {expected}'
    return ''


def quiet_cflib() -> None:
    """cflib's log records (one stack per failed attempt) stay off the console."""
    log = logging.getLogger('cflib')
    log.propagate = False
    if not any(isinstance(h, logging.NullHandler) for h in log.handlers):
        log.addHandler(logging.NullHandler())

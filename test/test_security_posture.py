"""Security posture: what SROS2 does with these wheels, and the bench defaults.

The PyPI Fast DDS (ros-fastrtps 2.14.5) is built without ``-DSECURITY=ON``: asking rclpy for
an enclave makes node creation fail with "doesn't have the security libraries". That is the
safe failure — a node told to enforce security never runs unencrypted — and this test pins
it, so a wheel update that brings the plugins (and makes an enclave test possible) shows up.
"""
from __future__ import annotations

import subprocess
import sys

import run as bootstrap  # the repo's run.py

PROBE = """
import rclpy
rclpy.init(args=['--ros-args', '--enclave', '/aerial_manipulator'])
try:
    rclpy.create_node('secure_probe')
except Exception as exc:
    print('REFUSED:', exc)
else:
    print('STARTED')
"""


def _probe(tmp_path, strategy: str) -> str:
    (tmp_path / 'enclaves' / 'aerial_manipulator').mkdir(parents=True)
    env = {'ROS_SECURITY_ENABLE': 'true', 'ROS_SECURITY_STRATEGY': strategy,
           'ROS_SECURITY_KEYSTORE': str(tmp_path), 'ROS_DOMAIN_ID': '0',
           'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST', 'PATH': '/usr/bin:/bin',
           'HOME': str(tmp_path)}
    out = subprocess.run([sys.executable, '-c', PROBE], env=env, capture_output=True,
                         text=True, timeout=60)
    return out.stdout + out.stderr


def test_enforced_security_refuses_to_run_insecure(tmp_path):
    text = _probe(tmp_path, 'Enforce')
    assert 'STARTED' not in text
    assert "doesn't have the security libraries" in text


def test_bench_default_keeps_dds_on_this_host():
    assert bootstrap.job_env({})['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'LOCALHOST'
    chosen = bootstrap.job_env({'ROS_AUTOMATIC_DISCOVERY_RANGE': 'SUBNET'})
    assert chosen['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'SUBNET'
    assert chosen['PATH'].split(':')[0].endswith('lib/aerial_manipulator')

#!/usr/bin/env python3
"""Can Fast DDS's data-sharing delivery carry the contract's per-sample messages? A check.

    python benchmarks/check_data_sharing.py

Issue 10 lists data sharing (Fast DDS's zero-copy delivery between processes of one
host) among the levers to try through an XML profile. rmw_fastrtps turns it off for every
writer unless RMW_FASTRTPS_USE_QOS_FROM_XML=1 leaves the QoS to the profile. With that set
and a profile that asks for data sharing (``ON``) on one topic, this creates one
publisher per message type in a fresh process: the contract's two per-sample types
(sensor_msgs/JointState, diagnostic_msgs/DiagnosticArray) and a bounded type beside them
(builtin_interfaces/Time, the control). Printed per type: created, or refused with Fast
DDS's reason. docs/performance.md "Data sharing: not for the contract's types": the
contract's types are unbounded (sequences and strings), and Fast DDS refuses data sharing
for unbounded types; with ``AUTO`` it falls back to the shared-memory transport in use.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
from pathlib import Path

TYPES = (('sensor_msgs.msg', 'JointState'), ('diagnostic_msgs.msg', 'DiagnosticArray'),
         ('builtin_interfaces.msg', 'Time'))
PROFILE = """<?xml version="1.0" encoding="UTF-8"?>
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <data_writer profile_name="{topic}">
    <qos><data_sharing><kind>ON</kind></data_sharing></qos>
    <historyMemoryPolicy>PREALLOCATED_WITH_REALLOC</historyMemoryPolicy>
  </data_writer>
</profiles>
"""
# one publisher on the profile's topic; prints the outcome as its last line
CHILD = """
import importlib, sys
import rclpy
module, name, topic = sys.argv[1:4]
rclpy.init()
node = rclpy.create_node('data_sharing_check')
try:
    node.create_publisher(getattr(importlib.import_module(module), name), topic, 10)
    print('created')
except Exception as error:
    print('refused')
node.destroy_node()
rclpy.shutdown()
"""


def check(module: str, name: str, folder: Path) -> str:
    """'created', or 'refused: <Fast DDS's reason>', or why the check did not run."""
    topic = f'/data_sharing_check_{name.lower()}'
    profile = folder / f'{name}.xml'
    profile.write_text(PROFILE.format(topic=topic))
    env = dict(os.environ, FASTRTPS_DEFAULT_PROFILES_FILE=str(profile),
               RMW_FASTRTPS_USE_QOS_FROM_XML='1', ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    run = subprocess.run([sys.executable, '-c', CHILD, module, name, topic],
                         capture_output=True, text=True, env=env, timeout=60)
    lines = (run.stdout + run.stderr).splitlines()
    outcome = run.stdout.split()[-1] if run.stdout.split() else f'exit status {run.returncode}'
    if outcome == 'refused':
        reasons = [line for line in lines if 'Data sharing' in line]
        # Fast DDS colours its log: keep the words
        reason = reasons[0].split('[37m')[-1].split('[34;1m')[0].strip('\x1b') if reasons \
            else '(no reason logged)'
        return f'refused: {reason}'
    return outcome


def main() -> int:
    with tempfile.TemporaryDirectory(prefix='check_data_sharing_') as folder:
        print('data sharing ON in an XML profile (RMW_FASTRTPS_USE_QOS_FROM_XML=1), one '
              'publisher per type:')
        for module, name in TYPES:
            print(f'  {module.split(".")[0]}/{name:<18} {check(module, name, Path(folder))}',
                  flush=True)
    return 0


if __name__ == '__main__':
    raise SystemExit(main())

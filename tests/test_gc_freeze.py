"""sil_common.ros.freeze_start_up_objects: a node's start-up objects leave the collector's
sweeps, and the garbage of the start-up is freed first (fresh interpreter each: freezing
this pytest process would change it for every later test)."""

from __future__ import annotations

import os
import subprocess
import sys

FREEZE = '''
import gc, weakref
from sil_common.ros import freeze_start_up_objects

class Cycle:
    pass

garbage = Cycle(); garbage.me = garbage          # start-up garbage: a reference cycle
dead = weakref.ref(garbage); del garbage
swept_before = len(gc.get_objects())
frozen = freeze_start_up_objects()
print(frozen, dead() is None, swept_before, len(gc.get_objects()), gc.get_freeze_count())
'''


def freeze(**environment: str) -> list[str]:
    env = dict(os.environ) | environment
    out = subprocess.run([sys.executable, '-c', FREEZE], capture_output=True, text=True,
                         env=env, timeout=60, check=True)
    return out.stdout.split()


def test_start_up_objects_are_frozen_after_the_garbage_is_collected():
    frozen, garbage_freed, swept_before, swept_after, freeze_count = freeze()
    assert (frozen, garbage_freed) == ('True', 'True')
    # rclpy and numpy alone are tens of thousands of objects: a sweep now sees a handful
    assert int(swept_before) > 10_000
    assert int(swept_after) < 100
    assert int(freeze_count) > int(swept_before) // 2


def test_sil_gc_freeze_0_leaves_the_collector_as_it_is():
    frozen, garbage_freed, swept_before, swept_after, freeze_count = freeze(SIL_GC_FREEZE='0')
    assert (frozen, garbage_freed, freeze_count) == ('False', 'False', '0')
    assert abs(int(swept_after) - int(swept_before)) < 100

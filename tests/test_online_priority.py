"""Helpers of the real-time session lower their own CPU priority (online.worker_policy)."""

from __future__ import annotations

import os
import threading

import pytest

from assistdlo.online.priority import WORKER_POLICIES, lower_priority
from assistdlo.params import load_params

pytestmark = pytest.mark.skipif(not hasattr(os, "sched_setscheduler"), reason="Linux scheduling API")


@pytest.mark.parametrize(("policy", "expected"), [("normal", os.SCHED_OTHER), ("batch", os.SCHED_BATCH),
                                                  ("idle", os.SCHED_IDLE)])
def test_lower_priority_sets_the_thread_policy_and_niceness(policy, expected):
    seen = {}

    def work():
        tid = threading.get_native_id()
        before = os.getpriority(os.PRIO_PROCESS, tid)
        lower_priority(3, policy, tid)
        seen["policy"] = os.sched_getscheduler(tid)
        seen["nice"] = os.getpriority(os.PRIO_PROCESS, tid) - before

    th = threading.Thread(target=work)  # a thread: the test process itself keeps its priority
    th.start()
    th.join()
    assert seen == {"policy": expected, "nice": 3}
    assert os.sched_getscheduler(0) == os.SCHED_OTHER


def test_worker_policy_parameter_lists_the_valid_policies():
    assert load_params().online.worker_policy == "idle"
    assert set(WORKER_POLICIES) == {"normal", "batch", "idle"}
    with pytest.raises(ValueError, match="worker_policy"):
        load_params(overrides={"online": {"worker_policy": "realtime"}})

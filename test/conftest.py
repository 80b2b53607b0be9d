"""Shared fixtures: an isolated rclpy context for tests that use DDS, kept to this host and one ROS domain.

At import, before any test initializes rclpy or starts a node, DDS discovery is restricted to this host
(``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``) and ``ROS_DOMAIN_ID`` is set to the run's domain, so every
context and every process the tests start is on it and talks to no other machine.
"""

import os

import pytest


def _run_domain_id() -> int:
    """``PROMP_TEST_DOMAIN_ID``, else ``ROS_DOMAIN_ID``, else one derived from the process id.

    Derived domains 1..100 keep clear of the default 0 and of the ids Fast DDS cannot map to ports;
    runs in parallel processes get different ones.
    """
    for variable in ("PROMP_TEST_DOMAIN_ID", "ROS_DOMAIN_ID"):
        if os.environ.get(variable, "").strip():
            return int(os.environ[variable])
    return 1 + os.getpid() % 100


DOMAIN_ID = _run_domain_id()
os.environ["ROS_DOMAIN_ID"] = str(DOMAIN_ID)
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"


def ros_domain_id() -> int:
    """ROS domain of this test run (see :func:`_run_domain_id`); also the tests' ``ROS_DOMAIN_ID``."""
    return DOMAIN_ID


@pytest.fixture(scope="session")
def ros_context():
    """An initialized rclpy Context of its own domain (not the default context), shut down after the run."""
    import rclpy

    context = rclpy.Context()
    rclpy.init(context=context, domain_id=ros_domain_id())
    yield context
    rclpy.shutdown(context=context)


@pytest.fixture(params=["numpy", "compiled"])
def each_kernel(request, monkeypatch):
    """Run the test once with each kernel of the library method (``PROMP_PREDICTOR_KERNEL``)."""
    monkeypatch.setenv("PROMP_PREDICTOR_KERNEL", request.param)
    return request.param

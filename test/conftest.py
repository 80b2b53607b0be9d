"""Shared fixtures: an isolated rclpy context for tests that use DDS."""

import os

import pytest


def ros_domain_id() -> int:
    """ROS domain of this test run: ``PROMP_TEST_DOMAIN_ID`` or one derived from the process id.

    Domains 1..100 keep clear of the default 0 and of the ids Fast DDS cannot
    map to ports; runs in parallel processes get different ones.
    """
    return int(os.environ.get("PROMP_TEST_DOMAIN_ID", 1 + os.getpid() % 100))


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

"""The tests' DDS environment (test/conftest.py): discovery on this host only, one ROS domain per run."""

import os
import subprocess
import sys

import conftest
from conftest import ros_domain_id


def test_processes_the_tests_start_discover_on_this_host_only_in_the_runs_domain(ros_context):
    assert ros_context.get_domain_id() == ros_domain_id()
    child = ("import os, rclpy\n"
             "context = rclpy.Context()\n"
             "rclpy.init(context=context)\n"
             "print(context.get_domain_id(), os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'])\n"
             "rclpy.shutdown(context=context)\n")
    ran = subprocess.run([sys.executable, "-c", child], capture_output=True, text=True, timeout=60)
    assert ran.returncode == 0, ran.stderr
    assert ran.stdout.split() == [str(ros_domain_id()), "LOCALHOST"]


def test_the_domain_is_promp_test_domain_id_else_ros_domain_id_else_one_from_the_pid(monkeypatch):
    monkeypatch.setenv("PROMP_TEST_DOMAIN_ID", "17")
    monkeypatch.setenv("ROS_DOMAIN_ID", "42")
    assert conftest._run_domain_id() == 17
    monkeypatch.delenv("PROMP_TEST_DOMAIN_ID")
    assert conftest._run_domain_id() == 42
    monkeypatch.setenv("ROS_DOMAIN_ID", "")
    assert conftest._run_domain_id() == 1 + os.getpid() % 100

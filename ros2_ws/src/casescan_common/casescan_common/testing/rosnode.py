"""An rclpy node in a context of its own, spun on demand by the test."""
from __future__ import annotations

import time
from typing import Any, Callable


class RosTestNode:
    """An rclpy node in a context of its own, spun on demand by the test.

    :param name: node name.
    """

    def __init__(self, name: str) -> None:
        """Create the context, the node and a single-threaded executor."""
        import rclpy
        from rclpy.executors import SingleThreadedExecutor

        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node(name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    def spin_once(self, timeout: float = 0.05) -> None:
        """Process at most one pending callback, waiting up to ``timeout`` s."""
        self.executor.spin_once(timeout_sec=timeout)

    def spin_for(self, duration: float) -> None:
        """Spin for ``duration`` seconds of wall time."""
        end = time.monotonic() + duration
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=min(0.05, max(0.0, end - time.monotonic())))

    def spin_until(self, predicate: Callable[[], bool], timeout: float = 10.0) -> bool:
        """Spin until ``predicate()`` is true or ``timeout`` s have passed.

        :returns: the last value of the predicate.
        """
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if predicate():
                return True
            self.executor.spin_once(timeout_sec=0.05)
        return bool(predicate())

    def wait_future(self, future: Any, timeout: float = 10.0) -> Any:
        """Spin until an rclpy future is done; return its result.

        :raises TimeoutError: when it is not done within ``timeout`` s.
        """
        if not self.spin_until(future.done, timeout):
            raise TimeoutError(f'future not done within {timeout} s')
        return future.result()

    def call(self, client: Any, request: Any, timeout: float = 10.0) -> Any:
        """Call a service once it is available and return the response.

        :raises TimeoutError: when the service does not appear or answer in time.
        """
        if not self.spin_until(client.service_is_ready, timeout):
            raise TimeoutError(f'service {client.srv_name} not available within {timeout} s')
        return self.wait_future(client.call_async(request), timeout)

    def node_names(self) -> set[str]:
        """Fully qualified names of the nodes currently in the ROS graph."""
        return {
            (ns.rstrip('/') + '/' + name) for name, ns in
            self.node.get_node_names_and_namespaces()
        }

    def close(self) -> None:
        """Destroy the node and shut its context down."""
        import rclpy

        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)

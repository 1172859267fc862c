"""Blocking calls to a target node's services from a node of its own (own rclpy context), with a
timeout: the base of the pip-only command-line clients (``wfs param``, ``wfs lifecycle``)."""

from __future__ import annotations

import time
from typing import Any


class ServiceError(RuntimeError):
    """The node's services are not there or did not answer in time."""


class ServiceClient:
    """Calls the services ``<node_name>/<what>`` (``domain``: default the environment's
    ``ROS_DOMAIN_ID``); raises :attr:`error` when one is not there or does not answer within
    ``timeout_s``."""

    error: type[Exception] = ServiceError
    client_name = "wfs_service_client"

    def __init__(self, node_name: str, timeout_s: float = 5.0, domain: int | None = None):
        import os

        import rclpy
        from rclpy.executors import SingleThreadedExecutor

        from ..ros.dds import loopback_profile

        self.node_name = node_name if node_name.startswith("/") else "/" + node_name
        self.timeout_s = float(timeout_s)
        self.ctx = rclpy.Context()
        with loopback_profile(os.environ):  # the node's DDS policy (this host only unless asked)
            rclpy.init(context=self.ctx, domain_id=domain)
            self.node = rclpy.create_node(self.client_name, context=self.ctx)
        self.executor = SingleThreadedExecutor(context=self.ctx)
        self.executor.add_node(self.node)
        self._clients: dict[str, Any] = {}

    def service_name(self, what: str) -> str:
        return self.node_name.rstrip("/") + "/" + what

    def _call(self, srv_type, what: str, request, resend: bool = True):
        """The response of ``<node_name>/<what>``; ``resend``: ask again when no response came
        within 1 s (one can be lost while the endpoints match), for requests that can be repeated."""
        client = self._clients.get(what)
        if client is None:
            client = self._clients[what] = self.node.create_client(srv_type, self.service_name(what))
        deadline = time.monotonic() + self.timeout_s
        while not client.service_is_ready():
            if time.monotonic() > deadline:
                raise self.error(
                    f"no service {client.srv_name} after {self.timeout_s:g} s "
                    "(is the node running, in this ROS_DOMAIN_ID?)"
                )
            self.executor.spin_once(timeout_sec=0.05)
        fut, sent = client.call_async(request), time.monotonic()
        while not fut.done():
            if time.monotonic() > deadline:
                raise self.error(f"{client.srv_name} did not answer within {self.timeout_s:g} s")
            if time.monotonic() - sent > 1.0 and resend:
                fut, sent = client.call_async(request), time.monotonic()
            self.executor.spin_once(timeout_sec=0.05)
        return fut.result()

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        self.ctx.try_shutdown()

"""fruitloc as a service: ``fruitloc serve`` (gRPC, :file:`locator.proto` in this package,
published for stubs in any language) and its Python client, :class:`fruitloc.client.LocatorClient`.

Needs the ``serve`` extra (``pip install fruitloc[serve]``: grpcio and protobuf).
``locator_pb2*.py`` are generated from ``locator.proto`` (``make proto``); do not edit them.
"""

from fruitloc.service._server import (DEFAULT_MAX_REQUEST_MB, DEFAULT_QUEUE, LocatorServer,
                                      LocatorService, ServeConfig)

__all__ = ["DEFAULT_MAX_REQUEST_MB", "DEFAULT_QUEUE", "LocatorServer", "LocatorService",
           "ServeConfig"]

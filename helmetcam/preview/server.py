"""The meshcat server process of ``helmetcam preview OUT``: meshcat's zmq/web bridge on localhost.

Run as ``python -m helmetcam.preview.server --port 7000``.  Unlike ``meshcat-server`` it binds
the web server to 127.0.0.1 only and starts its port search at ``--port``; it prints
``zmq_url=...`` and ``web_url=...`` (the port actually used) on stdout, then serves until killed.
"""

from __future__ import annotations

import argparse
import sys


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--port", type=int, default=7000, help="first web port to try")
    args = ap.parse_args(argv)
    from meshcat.servers import zmqserver

    class LocalBridge(zmqserver.ZMQWebSocketBridge):
        def make_app(self):
            app = super().make_app()
            listen = app.listen
            app.listen = lambda port, **kw: listen(port, address="127.0.0.1", **kw)
            return app

    zmqserver.DEFAULT_FILESERVER_PORT = args.port  # where the bridge starts its free-port search
    bridge = LocalBridge(host="127.0.0.1")
    print(f"zmq_url={bridge.zmq_url}", flush=True)
    print(f"web_url={bridge.web_url}", flush=True)
    try:
        bridge.run()
    except KeyboardInterrupt:
        pass
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""A controller process: sends one long navigate goal with the tree's certificate, then waits.

python goal_client.py ZENOH_CONFIG X Y
"""

from __future__ import annotations

import sys

from interfaces.action import ActionClient
from interfaces.keys import Keys
from interfaces.messages import NAVIGATE, NavigateGoal
from interfaces.session import ZenohSettings, open_session

config, x, y = sys.argv[1], float(sys.argv[2]), float(sys.argv[3])
session = open_session(ZenohSettings(config_file=config))
client = ActionClient(session, Keys(), NAVIGATE)
if not client.wait_for_server(30.0):
    sys.exit("navigate is not running")
handle = client.send(NavigateGoal(target=(x, y)), 120.0)
print("sent", flush=True)
result = client.wait(handle, 120.0)
print(result.status, result.code, flush=True)

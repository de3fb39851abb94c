"""The observation and action sizes that the networks, the trainer, the exporter and the test-model builder share.

The observation shape is the encoder's (``lcx_proto::sensor``, exported by the
bindings as ``lcx_env.OBS_SHAPE``: channels, grid rows, grid columns;
docs/design.md#5-sensor-encoding), never restated here.
"""

from __future__ import annotations

import lcx_env

OBS_SHAPE: tuple[int, int, int] = tuple(int(x) for x in lcx_env.OBS_SHAPE)
N_CONT = 3  # continuous actions: forward, right, rotate (BatchedEnv.step's actions_cont [K, 3])
N_DISC = 2  # the one discrete branch: observe (and communicate) or not

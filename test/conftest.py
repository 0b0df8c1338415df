import os

import pytest

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"


@pytest.fixture
def rig(tmp_path):
    from rosutil import RosRig
    r = RosRig(tmp_path)
    yield r
    r.close()

import os

import pytest
import warp as wp

wp.config.log_level = getattr(wp, "LOG_WARNING", 30)
os.environ.setdefault("WARP_SPHDEM_QUIET", "1")


def cuda_available() -> bool:
    return wp.get_cuda_device_count() > 0


DEVICES = ["cpu"] + (["cuda:0"] if cuda_available() else [])


@pytest.fixture(params=DEVICES)
def device(request):
    return request.param

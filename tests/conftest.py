import pytest
import warp as wp

wp.init()

_DEVICES = ["cpu"] + (["cuda:0"] if wp.get_cuda_device_count() > 0 else [])


@pytest.fixture(params=_DEVICES, ids=_DEVICES)
def device(request):
    return request.param

"""A twin traceback shows the user's frames first (issue 16), and the shim's hint for
np.hstack gives the concatenate that works for 1-D arrays."""
import pytest

from tests.twin.test_twin_run import twin_run


def test_error_in_the_shim_shows_the_users_line_first(tmp_path):
    p = twin_run(tmp_path, """
        from ulab import numpy as np

        def build():
            a = np.zeros(3)
            return np.hstack((a, a))

        build()
        """)
    assert p.returncode == 1
    err = p.stderr
    head, _, full = err.partition("[twin] full traceback")
    assert head.startswith("[twin] your code")
    assert 'script.py", line 6, in build' in head and "np.hstack((a, a))" in head
    assert "boards/twin/shim" not in head and "runpy" not in head and "boards/twin/run.py" not in head
    assert "UlabAbsentError" in head and "axis=0" in head
    assert "shim/ulab/numpy" in full                  # the full traceback follows, shim frames included
    assert head.index("script.py") < head.index("UlabAbsentError")


def test_error_in_firmware_lib_counts_as_the_users(tmp_path):
    p = twin_run(tmp_path, """
        from adcs import config
        config.save({"cycle_ms": 1}, "/adcs_config.json")
        """)
    assert p.returncode == 1
    head = p.stderr.partition("[twin] full traceback")[0]
    assert "adcs/config.py" in head and "script.py" in head and "ConfigError" in head


def test_hstack_hint_is_right_for_1d_and_2d():
    from ulab import numpy as np
    from ulab._names import HINTS

    a, b = np.array([1.0, 2.0]), np.array([3.0])
    assert "np.concatenate((a, b)) for 1-D arrays (axis=0" in HINTS["hstack"]
    assert np.concatenate((a, b)).tolist() == [1.0, 2.0, 3.0]             # the hint's 1-D form
    with pytest.raises(Exception):
        np.concatenate((a, b), axis=1)                                    # the old hint's, on 1-D
    m = np.concatenate((np.eye(2), np.zeros((2, 1))), axis=1)             # the hint's 2-D form
    assert m.shape == (2, 3)

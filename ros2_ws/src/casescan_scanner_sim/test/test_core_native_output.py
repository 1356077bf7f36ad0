"""PyBullet's C banners stay out of the logs; other native output passes through."""
from __future__ import annotations

import subprocess
import sys
import textwrap


def _run(code: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, '-c', textwrap.dedent(code)], capture_output=True,
                          text=True, timeout=120)


def test_world_prints_no_pybullet_banner() -> None:
    """Importing the world module and connecting a client prints neither banner."""
    out = _run("""
        from casescan_planner.core.casing import paper_casing
        from casescan_planner.core.cell import default_cell
        from casescan_scanner_sim.core.world import SimWorld
        world = SimWorld(default_cell(), paper_casing(with_features=False).mesh(0.05))
        world.close()
        SimWorld(default_cell(), paper_casing(with_features=False).mesh(0.05)).close()
        print('done')
        """)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == 'done'
    assert 'argv[0]' not in out.stdout + out.stderr
    assert 'pybullet build time' not in out.stdout + out.stderr


def test_bare_pybullet_prints_the_banners() -> None:
    """The oracle of the test above: PyBullet itself does print both lines."""
    out = _run("""
        import pybullet
        from pybullet_utils import bullet_client
        bullet_client.BulletClient(connection_mode=pybullet.DIRECT)
        """)
    assert 'pybullet build time' in out.stderr
    assert 'argv[0]=' in out.stdout


def test_other_native_output_is_kept_in_order() -> None:
    """Lines that match no pattern come out on their own descriptor, in order."""
    out = _run("""
        import os
        from casescan_scanner_sim.core.native_output import drop_native_lines
        with drop_native_lines([r'secret']):
            os.write(1, b'one\\nsecret line\\ntwo\\n')
            os.write(2, b'err secret\\nsecret err\\n')
            print('three')
            import ctypes
            libc = ctypes.CDLL(None)
            libc.printf(b'secret from C\\n')
            libc.printf(b'five from C\\n')
        print('four')
        """)
    assert out.returncode == 0, out.stderr
    assert out.stdout == 'one\ntwo\nthree\nfive from C\nfour\n'
    assert out.stderr == 'err secret\n'

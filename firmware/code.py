# CIRCUITPY/code.py: start the ADCS.
#
# On the PyCubed this runs at boot; progress is printed on the USB REPL (one
# status line every ``status_every`` cycles, plus every event).  The desktop
# twin runs the very same ``main`` with its own board (boards/twin/mission.py).
import gc


def main(board=None, cfg=None, log=None):
    from adcs import config
    if cfg is None:
        cfg = config.load()             # /adcs_config.json or /adcs_config.txt; defaults on any error
    if board is None:
        import adcs_board               # boards/<target>/adcs_board.py, copied to CIRCUITPY/lib
        board = adcs_board.Board()
    gc.collect()
    from adcs.app import ADCS
    adcs = ADCS(board, cfg, log=log)
    adcs.run()
    return adcs


if __name__ == "__main__":
    main()

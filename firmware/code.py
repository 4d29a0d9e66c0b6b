# CIRCUITPY/code.py: start the ADCS.
#
# On the PyCubed this runs at boot; progress is printed on the USB REPL (one
# status line every ``status_every`` cycles, plus every event).  The desktop
# twin runs the very same ``main`` with its own board (boards/twin/mission.py).
#
# On the board (no ``board`` given) code.py must never end: CircuitPython would stop the
# watchdog and idle at "Code done running" with the coils as they were.  Anything that escapes
# the ADCS (it catches per stage; this is its construction, or a bug) resets the
# microcontroller instead, and the next boot resumes from the persistent store
# (adcs/checkpoint.py).  Ctrl-C (KeyboardInterrupt) still reaches the REPL.
import gc


def main(board=None, cfg=None, log=None):
    on_board = board is None
    try:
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
    except Exception as e:  # noqa: BLE001 - on the board: never end, reset
        if not on_board:
            raise
        print("code.py: %s %s; resetting" % (type(e).__name__, e))
    import microcontroller
    microcontroller.reset()


if __name__ == "__main__":
    main()

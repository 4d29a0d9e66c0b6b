"""`adcs repl [--port P]`: a raw passthrough to the board's REPL (pyserial's miniterm).

Every key goes to the board, Ctrl-C (interrupt code.py) and Ctrl-D (soft reboot) included;
Ctrl-] quits, Ctrl-T opens miniterm's menu.  Without ``--port`` the single board's REPL port is
used (``ground/boardfind.py``).  ``adcs monitor`` is the decoded view.
"""
import sys

from ground import boardfind

NAME = "repl"
HELP = "raw REPL passthrough to the board (Ctrl-C/Ctrl-D go to the board, Ctrl-] quits)"


def add_arguments(p):
    p.add_argument("--port", help="REPL serial port (default: the single board found)")
    p.add_argument("--baud", type=int, default=115200, help="baud rate (USB CDC ignores it; default 115200)")


def run(args):
    import serial
    from serial.tools.miniterm import Miniterm
    try:
        port = args.port or boardfind.pick_board(need="repl").repl_port
    except boardfind.BoardError as e:
        print("adcs repl: %s" % e)
        return 2
    try:
        ser = serial.serial_for_url(port, args.baud, do_not_open=True)
        ser.open()
    except (serial.SerialException, OSError) as e:
        print("adcs repl: cannot open %s: %s" % (port, e))
        return 1
    term = Miniterm(ser, echo=False, eol="crlf", filters=["direct"])
    term.exit_character = chr(0x1D)
    term.menu_character = chr(0x14)
    term.set_rx_encoding("utf-8")
    term.set_tx_encoding("utf-8")
    sys.stderr.write("--- adcs repl on %s: Ctrl-] quits, Ctrl-C/Ctrl-D go to the board ---\n" % port)
    term.start()
    try:
        term.join(True)
    except KeyboardInterrupt:
        pass
    term.join()
    term.close()
    return 0

# CIRCUITPY/safemode.py: CircuitPython (>= 8.1) runs this file, instead of boot.py and code.py,
# after it entered safe mode: a brownout, a hard fault, a stack overflow, ...  (not for USER:
# the buttons at boot, which is the way to fix a bad safemode.py).  In safe mode nothing else
# runs, so on an unattended spacecraft this is the only way back to flight
# (../shared/reference/pycubed-hardware.md section 6).
#
# It records why (supervisor.runtime.safe_mode_reason) and how many times, as the persistent
# record /adcs_safe ("REASON count", adcs/persist.py: A/B slots with a CRC; boot.py has not run,
# so the drive is read-only to the code and the record lands in the NVM fallback), then resets
# the microcontroller into a normal boot.  The ADCS reads the record at its next boot
# (adcs/checkpoint.py) and logs the recovery; it resumes from its state record as after any reset.
# Nothing here may stop the reset: every step is guarded.
import microcontroller

try:
    import supervisor

    reason = str(supervisor.runtime.safe_mode_reason)
    reason = reason[reason.rfind(".") + 1:]
except Exception:  # noqa: BLE001
    reason = "UNKNOWN"

try:
    from adcs import persist

    data, _ = persist.load("/adcs_safe", 1)   # checkpoint.SAFE_RECORD beside /adcs_cal
    n = 0
    if data is not None:
        try:
            n = int(data.decode().split()[1])
        except Exception:  # noqa: BLE001
            n = 0
    persist.save("/adcs_safe", ("%s %d" % (reason, n + 1)).encode(), 1)
except Exception as e:  # noqa: BLE001 - record what we can, the reset matters more
    print("safemode.py: not recorded:", e)

print("safemode.py: safe mode (%s), resetting" % reason)
microcontroller.reset()

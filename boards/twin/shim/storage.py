"""CircuitPython ``storage`` stand-in: records mounts/remounts, touches no real disk."""

_mounts = {"/": {"readonly": True}}   # CIRCUITPY is read-only to code.py unless remounted in boot.py


class VfsFat:
    def __init__(self, block_device):
        self.block_device = block_device
        self.label = "CIRCUITPY"
        self.readonly = False

    @staticmethod
    def mkfs(block_device):
        pass


def mount(filesystem, mount_path, *, readonly=False):
    if mount_path in _mounts:
        raise OSError(1, "Mount point already in use: %s" % mount_path)
    _mounts[mount_path] = {"readonly": readonly, "fs": filesystem}


def umount(mount):
    key = mount if isinstance(mount, str) else next((k for k, v in _mounts.items() if v.get("fs") is mount), None)
    if key not in _mounts:
        raise OSError(22, "Invalid argument")
    del _mounts[key]


def remount(mount_path, readonly=False, *, disable_concurrent_write_protection=False):
    if mount_path not in _mounts:
        raise OSError(22, "Invalid argument")
    _mounts[mount_path]["readonly"] = readonly


def getmount(mount_path):
    if mount_path not in _mounts:
        raise OSError(22, "Invalid argument")
    return _mounts[mount_path].get("fs")


def erase_filesystem(extended=None):
    raise RuntimeError("erase_filesystem is not emulated on the twin")


def disable_usb_drive():
    pass


def enable_usb_drive():
    pass

# see __init__.py
float = 2


class _A:
    def __init__(self, shape, v):
        self.shape = shape if isinstance(shape, tuple) else (shape,)
        n = 1
        for s in self.shape:
            n *= s
        self._d = [v] * n

    def _i(self, k):
        if isinstance(k, tuple):
            if len(k) != 2 or not (0 <= k[0] < self.shape[0]) or not (0 <= k[1] < self.shape[1]):
                raise IndexError("index out of range")
            return k[0] * self.shape[1] + k[1]
        if not (0 <= k < self.shape[0]) or len(self.shape) != 1:
            raise IndexError("index out of range")
        return k

    def __getitem__(self, k):
        return self._d[self._i(k)]

    def __setitem__(self, k, v):
        self._d[self._i(k)] = v + 0.0

    def __len__(self):
        return self.shape[0]


def zeros(shape, dtype=None):
    return _A(shape, 0.0)


def ones(shape, dtype=None):
    return _A(shape, 1.0)


def frombuffer(buf, dtype=float):
    # construction only (adcs.igrf views its float32 array.array buffers): a 1-D array of the
    # buffer's length; this stand-in does not share the memory
    return _A(len(buf) // 4 if isinstance(buf, (bytes, bytearray)) else len(buf), 0.0)

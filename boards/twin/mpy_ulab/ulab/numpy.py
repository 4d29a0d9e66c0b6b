# ulab.numpy stand-in: any name is the same inert object (see __init__.py).


class _Inert:
    def __call__(self, *a, **k):
        return self

    def __getattr__(self, name):
        return self

    def __getitem__(self, i):
        return self


INERT = _Inert()
pi = 3.141592653589793
e = 2.718281828459045
inf = float("inf")
nan = float("nan")
float = 102


def __getattr__(name):
    return INERT

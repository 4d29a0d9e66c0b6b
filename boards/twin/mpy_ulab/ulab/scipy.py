# ulab.scipy stand-in (see __init__.py): linalg, optimize, ... are the inert object.
from ulab.numpy import INERT

linalg = optimize = signal = special = INERT

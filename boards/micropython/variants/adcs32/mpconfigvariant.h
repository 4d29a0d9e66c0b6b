// Unix-port variant "adcs32": a 32-bit MicroPython v1.25.0 (the core CircuitPython 10 is built
// on) configured as close to CircuitPython 10 on the SAMD51 (PyCubed) as the unix port allows.
// Every choice is stated against CircuitPython's py/circuitpy_mpconfig.h in
// boards/micropython/README.md.  Copied into ports/unix/variants/ by boards/micropython/build.sh.

// Feature level of a "full build" port (CIRCUITPY_FULL_BUILD = 1 on the SAMD51).
#define MICROPY_CONFIG_ROM_LEVEL (MICROPY_CONFIG_ROM_LEVEL_EXTRA_FEATURES)

// circuitpy_mpconfig.h: MICROPY_OBJ_REPR_C (qstrs, 31-bit ints and 30-bit floats in one word).
// REPR_C needs the word types declared here (the unix port's mpconfigport.h leaves them to us).
#define MICROPY_OBJ_REPR (MICROPY_OBJ_REPR_C)
typedef int mp_int_t;                   // pointer size under -m32
typedef unsigned int mp_uint_t;

// circuitpy_mpconfig.h: MICROPY_FLOAT_IMPL_FLOAT (single precision; no double anywhere).
#define MICROPY_FLOAT_IMPL (MICROPY_FLOAT_IMPL_FLOAT)
// atmel-samd LONGINT_IMPL = MPZ (time.monotonic_ns() and 64-bit ns times need long ints).
#define MICROPY_LONGINT_IMPL (MICROPY_LONGINT_IMPL_MPZ)

// Parser/compiler settings of circuitpy_mpconfig.h (they set the import heap of a .py file).
#define MICROPY_ALLOC_PARSE_CHUNK_INIT   (16)
#define MICROPY_COMP_CONST               (1)
#define MICROPY_COMP_MODULE_CONST        (1)
#define MICROPY_COMP_DOUBLE_TUPLE_ASSIGN (1)
#define MICROPY_COMP_TRIPLE_TUPLE_ASSIGN (0)
#define MICROPY_ENABLE_DOC_STRING        (0)
#define MICROPY_ENABLE_SOURCE_LINE       (1)
#define MICROPY_QSTR_BYTES_IN_HASH       (1)
#define MICROPY_ENABLE_PYSTACK           (1)
#define MICROPY_GC_ALLOC_THRESHOLD       (0)
#define MICROPY_ENABLE_FINALISER         (1)
#define MICROPY_FLOAT_HIGH_QUALITY_HASH  (0)
#define MICROPY_OPT_MPZ_BITWISE          (0)
#define MICROPY_CPYTHON_COMPAT           (1)
#define MICROPY_PY_BUILTINS_COMPLEX      (1)
#define MICROPY_PY_FSTRINGS              (1)
#define MICROPY_PY_ALL_SPECIAL_METHODS   (1)
#define MICROPY_MODULE_BUILTIN_SUBPACKAGES (1)   // `import ulab.numpy` works, as on the board
// ulab requires reverse special methods (circuitpy_mpconfig.h checks it); on in a full build.
#define MICROPY_PY_REVERSE_SPECIAL_METHODS (1)

// ulab 6.5.3 as CircuitPython configures it: circuitpy_mpconfig.h sets ULAB_SUPPORTS_COMPLEX 0
// and ULAB_NUMPY_HAS_RANDOM_MODULE 0; everything else is ulab.h's default (ULAB_MAX_DIMS 2,
// scipy with linalg/optimize/signal/special, utils, no user module, curve_fit compiled out,
// NDARRAY_BINARY_USES_FUN_POINTER 0, ULAB_HAS_DTYPE_OBJECT 0).  Stated explicitly here so that
// the build does not depend on ulab.h's defaults staying what they are.
#define ULAB_SUPPORTS_COMPLEX            (0)
#define ULAB_NUMPY_HAS_RANDOM_MODULE     (0)
#define ULAB_MAX_DIMS                    2      // no parentheses: ulab.__version__ stringifies it ("6.5.3-2D")
#define ULAB_HAS_USER_MODULE             (0)
#define ULAB_HAS_DTYPE_OBJECT            (0)

// Measurement aids the board does not have (no effect on the heap unless called):
// micropython.mem_info() (CircuitPython sets MICROPY_PY_MICROPYTHON_MEM_INFO 0).
#define MICROPY_PY_MICROPYTHON_MEM_INFO  (1)

#include "../mpconfigvariant_common.h"

// circuitpy_mpconfig.h: MICROPY_ERROR_REPORTING_NORMAL in a full build (the unix port's common
// settings above make it DETAILED, which formats longer messages on the heap).
#undef MICROPY_ERROR_REPORTING
#define MICROPY_ERROR_REPORTING          (MICROPY_ERROR_REPORTING_NORMAL)

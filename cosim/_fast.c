/* _fast.c: the step loop's C calls as a CPython extension module (cosim/native.py, fast_module).
 *
 * cosim/_stepper.c (the plant phase) and cosim/_links.c (the constant-delay links)
 * are compiled into this one shared object. Python sets their structs up through
 * ctypes, which loads the same file; the calls made every step go through the
 * METH_FASTCALL functions below instead, because a ctypes call costs about a
 * microsecond of argument conversion and GIL hand-off (bench/step_overhead.py),
 * several times the work of a step of small plants. The GIL stays held: these calls
 * are microseconds long, and handing the GIL over at every step let another thread
 * (the trace writer's) take it for up to a switch interval.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>

#include "_stepper.c"
#include "_links.c"

static int take_args(PyObject *const *args, Py_ssize_t nargs, Py_ssize_t want, const char *name)
{
    if (nargs != want) {
        PyErr_Format(PyExc_TypeError, "%s takes %zd arguments (%zd given)", name, want, nargs);
        return -1;
    }
    return 0;
}

/* step(step struct address, t, h) -> cosim_step's result */
static PyObject *fast_step(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    if (take_args(args, nargs, 3, "step"))
        return NULL;
    Step *s = (Step *)PyLong_AsVoidPtr(args[0]);
    double t = PyFloat_AsDouble(args[1]);
    double h = PyFloat_AsDouble(args[2]);
    if (PyErr_Occurred())
        return NULL;
    return PyLong_FromLong(cosim_step(s, t, h));
}

/* check(step struct address) -> cosim_check's result */
static PyObject *fast_check(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    if (take_args(args, nargs, 1, "check"))
        return NULL;
    Step *s = (Step *)PyLong_AsVoidPtr(args[0]);
    if (PyErr_Occurred())
        return NULL;
    return PyLong_FromLong(cosim_check(s));
}

/* links_push(table address, n, Y address, k) */
static PyObject *fast_links_push(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    if (take_args(args, nargs, 4, "links_push"))
        return NULL;
    int64_t *table = (int64_t *)PyLong_AsVoidPtr(args[0]);
    long n = PyLong_AsLong(args[1]);
    const double *Y = (const double *)PyLong_AsVoidPtr(args[2]);
    long k = PyLong_AsLong(args[3]);
    if (PyErr_Occurred())
        return NULL;
    cosim_links_push(table, n, Y, k);
    Py_RETURN_NONE;
}

/* links_release(table address, n, k) */
static PyObject *fast_links_release(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    if (take_args(args, nargs, 3, "links_release"))
        return NULL;
    int64_t *table = (int64_t *)PyLong_AsVoidPtr(args[0]);
    long n = PyLong_AsLong(args[1]);
    long k = PyLong_AsLong(args[2]);
    if (PyErr_Occurred())
        return NULL;
    cosim_links_release(table, n, k);
    Py_RETURN_NONE;
}

static PyMethodDef fast_methods[] = {
    {"step", (PyCFunction)(void (*)(void))fast_step, METH_FASTCALL, "cosim_step(step, t, h)"},
    {"check", (PyCFunction)(void (*)(void))fast_check, METH_FASTCALL, "cosim_check(step)"},
    {"links_push", (PyCFunction)(void (*)(void))fast_links_push, METH_FASTCALL, "cosim_links_push(table, n, Y, k)"},
    {"links_release", (PyCFunction)(void (*)(void))fast_links_release, METH_FASTCALL,
     "cosim_links_release(table, n, k)"},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef fast_module = {PyModuleDef_HEAD_INIT, "_fast", NULL, -1, fast_methods};

PyMODINIT_FUNC PyInit__fast(void) { return PyModule_Create(&fast_module); }

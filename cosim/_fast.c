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
#include <string.h>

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

/* stretch(step struct address, k, n, h) -> -1, or (cosim_step's result, step) of the first step
 * of k .. k + n - 1 that did not go well (cosim_step_stretch) */
static PyObject *fast_stretch(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    if (take_args(args, nargs, 4, "stretch"))
        return NULL;
    Step *s = (Step *)PyLong_AsVoidPtr(args[0]);
    long k = PyLong_AsLong(args[1]);
    long n = PyLong_AsLong(args[2]);
    double h = PyFloat_AsDouble(args[3]);
    if (PyErr_Occurred())
        return NULL;
    long at = k;
    long r = cosim_step_stretch(s, k, n, h, &at);
    if (r == -1)
        return PyLong_FromLong(-1);
    return Py_BuildValue("(ll)", r, at);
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

/* A controller's call (`controller_call`): what the step loop does for it each step, set up once by
 * `controller_call_new`. The objects are held (strong references) for the capsule's life; Y and the
 * input buffer are float64 arrays the plan keeps and never resizes, so their data pointers hold. */
typedef struct {
    PyObject *step, *inputs, *Y, *buf, *idx, *src;   /* src: where the size-1 inputs are read (buf or Y) */
    double *y, *b;
    const Py_ssize_t *at;                            /* the Y slot of each of buf's values */
    Py_ssize_t n_at, n_scalars, n_outs;
    PyObject **scalar_names, **out_names;            /* held */
    Py_ssize_t *scalar_pos, *out_start, *out_size;
    char name[256];                                  /* the controller's, for a crash report (_crash.c) */
} ControllerCall;

static const char CALL_CAPSULE[] = "cosim.controller_call";

static void controller_call_free(PyObject *capsule)
{
    ControllerCall *c = (ControllerCall *)PyCapsule_GetPointer(capsule, CALL_CAPSULE);
    if (c == NULL)
        return;
    for (Py_ssize_t i = 0; i < c->n_scalars; i++)
        Py_XDECREF(c->scalar_names[i]);
    for (Py_ssize_t i = 0; i < c->n_outs; i++)
        Py_XDECREF(c->out_names[i]);
    Py_XDECREF(c->step); Py_XDECREF(c->inputs); Py_XDECREF(c->Y); Py_XDECREF(c->buf); Py_XDECREF(c->idx);
    PyMem_Free(c->scalar_names); PyMem_Free(c->out_names);
    PyMem_Free(c->scalar_pos); PyMem_Free(c->out_start); PyMem_Free(c->out_size);
    PyMem_Free(c);
}

/* The data of a C-contiguous array of `itemsize`-byte items, writable if asked, and its length. */
static void *array_data(PyObject *a, Py_ssize_t itemsize, int writable, Py_ssize_t *n, const char *what)
{
    Py_buffer v;
    if (PyObject_GetBuffer(a, &v, PyBUF_C_CONTIGUOUS | (writable ? PyBUF_WRITABLE : 0)) < 0)
        return NULL;
    void *data = v.buf;
    int ok = v.itemsize == itemsize;
    *n = v.len / itemsize;
    PyBuffer_Release(&v);
    if (!ok) {
        PyErr_Format(PyExc_TypeError, "controller_call_new: %s is not an array of %zd-byte items", what, itemsize);
        return NULL;
    }
    return data;
}

/* A tuple of names and one of ints, of the same length, into held names and a Py_ssize_t array. */
static int names_and_ints(PyObject *names, PyObject *ints, Py_ssize_t *n, PyObject ***out_names,
                          Py_ssize_t **out_ints, PyObject *sizes, Py_ssize_t **out_sizes)
{
    if (!PyTuple_Check(names) || !PyTuple_Check(ints) || PyTuple_GET_SIZE(ints) != PyTuple_GET_SIZE(names)
        || (sizes != NULL && (!PyTuple_Check(sizes) || PyTuple_GET_SIZE(sizes) != PyTuple_GET_SIZE(names)))) {
        PyErr_SetString(PyExc_TypeError, "controller_call_new: names and positions are tuples of one length");
        return -1;
    }
    Py_ssize_t m = PyTuple_GET_SIZE(names);
    *out_names = PyMem_Calloc(m + 1, sizeof(PyObject *));
    *out_ints = PyMem_Calloc(m + 1, sizeof(Py_ssize_t));
    if (sizes != NULL)
        *out_sizes = PyMem_Calloc(m + 1, sizeof(Py_ssize_t));
    if (*out_names == NULL || *out_ints == NULL || (sizes != NULL && *out_sizes == NULL)) {
        PyErr_NoMemory();
        return -1;
    }
    for (Py_ssize_t i = 0; i < m; i++) {
        (*out_names)[i] = Py_NewRef(PyTuple_GET_ITEM(names, i));
        *n = i + 1;
        (*out_ints)[i] = PyLong_AsSsize_t(PyTuple_GET_ITEM(ints, i));
        if (sizes != NULL)
            (*out_sizes)[i] = PyLong_AsSsize_t(PyTuple_GET_ITEM(sizes, i));
    }
    return PyErr_Occurred() ? -1 : 0;
}

/* controller_call_new(step, inputs, Y, idx or None, buf, scalar names, their positions, output names,
 * their Y starts, their sizes, the controller's name) -> a capsule for controller_call */
static PyObject *fast_controller_call_new(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    if (take_args(args, nargs, 11, "controller_call_new"))
        return NULL;
    const char *name = PyUnicode_Check(args[10]) ? PyUnicode_AsUTF8(args[10]) : NULL;
    if (name == NULL) {
        if (!PyErr_Occurred())
            PyErr_SetString(PyExc_TypeError, "controller_call_new: the controller's name is a str");
        return NULL;
    }
    ControllerCall *c = PyMem_Calloc(1, sizeof(ControllerCall));
    if (c == NULL)
        return PyErr_NoMemory();
    PyObject *capsule = PyCapsule_New(c, CALL_CAPSULE, controller_call_free);
    if (capsule == NULL) {
        PyMem_Free(c);
        return NULL;
    }
    crash_copy(c->name, sizeof c->name, name);
    c->step = Py_NewRef(args[0]);
    c->inputs = Py_NewRef(args[1]);
    c->Y = Py_NewRef(args[2]);
    c->buf = Py_NewRef(args[4]);
    c->src = args[3] == Py_None ? c->Y : c->buf;
    Py_ssize_t n_y, n_buf;
    if (!PyDict_CheckExact(c->inputs)) {
        PyErr_SetString(PyExc_TypeError, "controller_call_new: inputs is a dict");
        goto fail;
    }
    if ((c->y = array_data(c->Y, 8, 1, &n_y, "Y")) == NULL || (c->b = array_data(c->buf, 8, 1, &n_buf, "buf")) == NULL)
        goto fail;
    if (args[3] != Py_None) {
        c->idx = Py_NewRef(args[3]);
        if ((c->at = array_data(c->idx, sizeof(Py_ssize_t), 0, &c->n_at, "idx")) == NULL)
            goto fail;
        for (Py_ssize_t i = 0; i < c->n_at; i++)
            if (c->at[i] < 0 || c->at[i] >= n_y || c->n_at > n_buf) {
                PyErr_SetString(PyExc_IndexError, "controller_call_new: an input slot outside Y or buf");
                goto fail;
            }
    }
    if (names_and_ints(args[5], args[6], &c->n_scalars, &c->scalar_names, &c->scalar_pos, NULL, NULL) < 0
        || names_and_ints(args[7], args[8], &c->n_outs, &c->out_names, &c->out_start, args[9], &c->out_size) < 0)
        goto fail;
    for (Py_ssize_t i = 0; i < c->n_scalars; i++)
        if (c->scalar_pos[i] < 0 || c->scalar_pos[i] >= (c->src == c->Y ? n_y : n_buf)) {
            PyErr_SetString(PyExc_IndexError, "controller_call_new: a size-1 input outside Y or buf");
            goto fail;
        }
    for (Py_ssize_t i = 0; i < c->n_outs; i++)
        if (c->out_start[i] < 0 || c->out_size[i] < 1 || c->out_start[i] + c->out_size[i] > n_y) {
            PyErr_SetString(PyExc_IndexError, "controller_call_new: an output outside Y");
            goto fail;
        }
    return capsule;
fail:
    Py_DECREF(capsule);
    return NULL;
}

/* One float of an output: a Python float (np.float64 is one) or int. 0 if it is neither. */
static int output_float(PyObject *v, double *x)
{
    if (PyFloat_Check(v)) {
        *x = PyFloat_AS_DOUBLE(v);
        return 1;
    }
    if (PyLong_Check(v)) {
        *x = PyLong_AsDouble(v);
        if (*x == -1.0 && PyErr_Occurred()) {
            PyErr_Clear();
            return 0;
        }
        return 1;
    }
    return 0;
}

/* Store `result`'s outputs into Y as the loop's Python did (a float for a size-1 port; a float64
 * array of the port's size, or a list or tuple of floats, for a vector port). 0 at the first output
 * that is none of these, or absent: the caller then stores (or rejects) the result in Python. */
static int store_outputs(ControllerCall *c, PyObject *result)
{
    if (!PyDict_Check(result))
        return 0;
    for (Py_ssize_t o = 0; o < c->n_outs; o++) {
        PyObject *v = PyDict_GetItemWithError(result, c->out_names[o]);
        double *dst = c->y + c->out_start[o];
        Py_ssize_t size = c->out_size[o];
        if (v == NULL) {
            PyErr_Clear();
            return 0;
        }
        if (size == 1) {
            if (!output_float(v, dst))
                return 0;
        } else if (PyObject_CheckBuffer(v)) {     /* a float64 array of the port's size, strided or not */
            Py_buffer view;
            if (PyObject_GetBuffer(v, &view, PyBUF_RECORDS_RO) < 0) {
                PyErr_Clear();
                return 0;
            }
            const char *f = view.format;
            int ok = view.ndim == 1 && view.shape[0] == size && view.itemsize == 8 && f != NULL
                     && (strcmp(f, "d") == 0 || strcmp(f, "<d") == 0 || strcmp(f, "=d") == 0 || strcmp(f, "@d") == 0);
            if (ok && view.strides[0] == 8) {
                memmove(dst, view.buf, 8 * size);
            } else if (ok) {
                for (Py_ssize_t i = 0; i < size; i++)
                    memcpy(dst + i, (const char *)view.buf + i * view.strides[0], 8);
            }
            PyBuffer_Release(&view);
            if (!ok)
                return 0;
        } else if (PyList_CheckExact(v) || PyTuple_CheckExact(v)) {
            if (PySequence_Fast_GET_SIZE(v) != size)
                return 0;
            PyObject **items = PySequence_Fast_ITEMS(v);
            for (Py_ssize_t i = 0; i < size; i++)
                if (!output_float(items[i], dst + i))
                    return 0;
        } else {
            return 0;
        }
    }
    return 1;
}

/* controller_call(capsule, t, give_back) -> the capsule itself once the outputs are stored, else the
 * step's result (whatever it is): when `give_back` is true (the first call: the caller checks it) or
 * when store_outputs could not store it. Gathers the inputs
 * (vector inputs are views of buf; a size-1 input is set in the dict as the np.float64 that indexing
 * buf or Y gives), calls step(t, inputs) and stores its outputs into Y. */
static PyObject *fast_controller_call(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    if (take_args(args, nargs, 3, "controller_call"))
        return NULL;
    ControllerCall *c = (ControllerCall *)PyCapsule_GetPointer(args[0], CALL_CAPSULE);
    if (c == NULL)
        return NULL;
    for (Py_ssize_t i = 0; i < c->n_at; i++)
        c->b[i] = c->y[c->at[i]];
    for (Py_ssize_t i = 0; i < c->n_scalars; i++) {
        PyObject *v = PySequence_GetItem(c->src, c->scalar_pos[i]);
        if (v == NULL || PyDict_SetItem(c->inputs, c->scalar_names[i], v) < 0) {
            Py_XDECREF(v);
            return NULL;
        }
        Py_DECREF(v);
    }
    PyObject *call_args[2] = {args[1], c->inputs};
    double t = PyFloat_AsDouble(args[1]);
    if (t == -1.0 && PyErr_Occurred())
        return NULL;
    crash_controller_t = t;             /* a crash in the step names the controller (_crash.c) */
    crash_controller = c->name;
    PyObject *result = PyObject_Vectorcall(c->step, call_args, 2, NULL);
    crash_controller = NULL;
    if (result == NULL)
        return NULL;
    if (store_outputs(c, result) && !PyObject_IsTrue(args[2])) {
        Py_DECREF(result);
        return Py_NewRef(args[0]);
    }
    return result;
}

static PyMethodDef fast_methods[] = {
    {"step", (PyCFunction)(void (*)(void))fast_step, METH_FASTCALL, "cosim_step(step, t, h)"},
    {"check", (PyCFunction)(void (*)(void))fast_check, METH_FASTCALL, "cosim_check(step)"},
    {"stretch", (PyCFunction)(void (*)(void))fast_stretch, METH_FASTCALL, "cosim_step_stretch(step, k, n, h)"},
    {"links_push", (PyCFunction)(void (*)(void))fast_links_push, METH_FASTCALL, "cosim_links_push(table, n, Y, k)"},
    {"links_release", (PyCFunction)(void (*)(void))fast_links_release, METH_FASTCALL,
     "cosim_links_release(table, n, k)"},
    {"controller_call_new", (PyCFunction)(void (*)(void))fast_controller_call_new, METH_FASTCALL,
     "controller_call_new(step, inputs, Y, idx, buf, scalar_names, scalar_positions, out_names, out_starts, out_sizes, "
     "name)"},
    {"controller_call", (PyCFunction)(void (*)(void))fast_controller_call, METH_FASTCALL,
     "controller_call(call, t, give_back)"},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef fast_module = {PyModuleDef_HEAD_INIT, "_fast", NULL, -1, fast_methods};

PyMODINIT_FUNC PyInit__fast(void) { return PyModule_Create(&fast_module); }

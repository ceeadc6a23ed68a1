/*
 * am_sim_py.c - host library only: CPython fast-call entry points of the compiled loop.
 *
 * Copyright (C) 2026 the aerial_manipulator authors. GPLv3 (see firmware/LICENSE).
 *
 * The loop returns to Python every few physics steps (the 500 Hz graph, the 100 Hz
 * setpoints), so the cost of a call counts: a ctypes call converts each argument through
 * Python objects (~1-3 us), these METH_FASTCALL functions take the context's address and plain
 * numbers directly (~0.1 us). Everything else is bound with ctypes
 * (aerial_manipulator.sim.loop_native), from the same shared object.
 *
 *   run(addr, n) -> (steps done, IMU, pose, log rows as bytes of doubles or None)  am_sim_run
 *   put(addr, kind, a0, a1, a2, b, stamp) -> 0 | -1 | -2              am_sim_put_now
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>

#include "am_sim_loop.h"

static am_sim_t *ctx_of(PyObject *addr) {
  am_sim_t *s = (am_sim_t *)PyLong_AsVoidPtr(addr);
  if (s == NULL && !PyErr_Occurred()) {
    PyErr_SetString(PyExc_ValueError, "null am_sim_t address");
  }
  return s;
}

static PyObject *rows(const double *buf, int64_t n, int width) {
  if (n == 0) {
    Py_RETURN_NONE;
  }
  return PyBytes_FromStringAndSize((const char *)buf, (Py_ssize_t)(n * width * sizeof(double)));
}

static PyObject *py_run(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
  (void)self;
  if (nargs != 2) {
    PyErr_SetString(PyExc_TypeError, "run(addr, n)");
    return NULL;
  }
  am_sim_t *s = ctx_of(args[0]);
  const long long n = PyLong_AsLongLong(args[1]);
  if (s == NULL || (n == -1 && PyErr_Occurred())) {
    return NULL;
  }
  int64_t done;
  Py_BEGIN_ALLOW_THREADS   /* as the bindings' mj_step and a ctypes call: other threads run */
  done = am_sim_run(s, n);
  Py_END_ALLOW_THREADS
  PyObject *imu = rows(s->imu_out, s->counts[0], AM_SIM_IMU);
  PyObject *poses = rows(s->mocap_out, s->counts[1], AM_SIM_POSE);
  PyObject *logs = rows(s->log_out, s->counts[2], AM_SIM_TEL);
  if (imu == NULL || poses == NULL || logs == NULL) {
    Py_XDECREF(imu);
    Py_XDECREF(poses);
    Py_XDECREF(logs);
    return NULL;
  }
  return Py_BuildValue("(LNNN)", (long long)done, imu, poses, logs);
}

static PyObject *py_put(PyObject *self, PyObject *const *args, Py_ssize_t nargs) {
  (void)self;
  if (nargs != 7) {
    PyErr_SetString(PyExc_TypeError, "put(addr, kind, a0, a1, a2, b, stamp)");
    return NULL;
  }
  am_sim_t *s = ctx_of(args[0]);
  const long kind = PyLong_AsLong(args[1]);
  double v[5];
  for (int i = 0; i < 5; i++) {
    v[i] = PyFloat_AsDouble(args[2 + i]);
  }
  if (s == NULL || PyErr_Occurred()) {
    return NULL;
  }
  return PyLong_FromLong(am_sim_put_now(s, (int32_t)kind, v[0], v[1], v[2], v[3], v[4]));
}

static PyMethodDef methods[] = {
    {"run", (PyCFunction)(void (*)(void))py_run, METH_FASTCALL, "am_sim_run"},
    {"put", (PyCFunction)(void (*)(void))py_put, METH_FASTCALL, "am_sim_put_now"},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_amsim", NULL, -1, methods,
                                    NULL, NULL, NULL, NULL};

PyMODINIT_FUNC PyInit__amsim(void) {
  return PyModule_Create(&module);
}

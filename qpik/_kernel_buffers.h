/*
 * Shared by qpik's compiled kernels (_planar_kernel.c, _qp_kernel.c): float64 arrays read and written in
 * place through the CPython buffer protocol (no numpy headers), and the argument checks of a METH_FASTCALL
 * function. Every error sets a Python exception that says what was wrong and what was expected.
 */
#ifndef QPIK_KERNEL_BUFFERS_H
#define QPIK_KERNEL_BUFFERS_H

#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <string.h>

typedef struct {
    Py_buffer view;
    int held;       /* the view is acquired (release_all releases it) */
    Py_ssize_t len; /* number of doubles */
    double *p;
} Buf;

/* Read ``obj`` as a C-contiguous float64 buffer (writable when asked) of at least ``need`` values; None is
   accepted (and leaves ``b`` empty) when ``optional``. */
static int get_buf(PyObject *obj, Buf *b, int writable, int optional, Py_ssize_t need, const char *what) {
    b->held = 0;
    b->len = 0;
    b->p = NULL;
    if (optional && obj == Py_None) return 0;
    int flags = PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | (writable ? PyBUF_WRITABLE : 0);
    if (PyObject_GetBuffer(obj, &b->view, flags) < 0) return -1;
    b->held = 1;
    if (b->view.itemsize != 8 || b->view.format == NULL || strcmp(b->view.format, "d") != 0) {
        PyErr_Format(PyExc_TypeError, "%s must be a contiguous float64 array", what);
        return -1;
    }
    b->len = b->view.len / 8;
    b->p = (double *)b->view.buf;
    if (b->len < need) {
        PyErr_Format(PyExc_ValueError, "%s holds %zd values, %zd are needed", what, b->len, need);
        return -1;
    }
    return 0;
}

/* Release the ``count`` buffers of ``bufs`` that are held. */
static void release_all(Buf *bufs, int count) {
    for (int i = 0; i < count; i++) {
        if (bufs[i].held) PyBuffer_Release(&bufs[i].view);
        bufs[i].held = 0;
    }
}

/* 0 when ``nargs == want``, else -1 with a TypeError naming the signature. */
static int check_nargs(Py_ssize_t nargs, Py_ssize_t want, const char *signature) {
    if (nargs == want) return 0;
    PyErr_Format(PyExc_TypeError, "%s takes %zd arguments", signature, want);
    return -1;
}

/* -1 with a ValueError: ``what`` holds ``got`` values where ``want`` are expected. */
static int size_error(const char *what, Py_ssize_t got, Py_ssize_t want) {
    PyErr_Format(PyExc_ValueError, "%s holds %zd values, %zd expected", what, got, want);
    return -1;
}

#endif

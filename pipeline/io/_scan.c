/* The record heads of a decompressed MCAP chunk, in one pass (pipeline.io.container.record_heads).
 *
 * A chunk is a run of records: opcode (u8), content length (u64), content. The reader's hot loop walked them in
 * Python, ~1 us a record (a replayed frame of the biped's logs has 14); this loop writes each record's opcode, start,
 * end, first two content bytes (a message's channel id) and, for a message, its log time (content bytes 6..14) into
 * arrays the caller allocated with room for len(buf) / 9 + 1 records, and releases the GIL.
 *
 * Returns (records, status, at): status 0 when the records tile the chunk; 1 when the record at byte `at` is cut
 * short before its head (11 bytes: opcode, length, channel id) or, for a message, before its log time (23 bytes);
 * 2 when the record at `at` runs past the chunk's end (it is the last one written, its end clipped to the chunk's);
 * 3 when the message at `at`, the chunk's last record, is shorter than a message's header (23 bytes).
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <stdint.h>
#include <string.h>

#define OP_MESSAGE 0x05

static uint64_t le64(const unsigned char *p) {
    uint64_t x = 0;
    for (int i = 7; i >= 0; i--) x = (x << 8) | p[i];
    return x;
}

static PyObject *py_record_heads(PyObject *self, PyObject *args) {
    Py_buffer b, op, start, end, cid, t;
    if (!PyArg_ParseTuple(args, "y*w*w*w*w*w*", &b, &op, &start, &end, &cid, &t)) return NULL;
    PyObject *out = NULL;
    const Py_ssize_t n = b.len, cap = n / 9 + 1;
    if (op.len != cap || start.len != cap * 8 || end.len != cap * 8 || cid.len != cap * 8 || t.len != cap * 8) {
        PyErr_Format(PyExc_ValueError, "record_heads: output buffers need room for %zd records", cap);
    } else {
        const unsigned char *buf = (const unsigned char *)b.buf;
        unsigned char *o = (unsigned char *)op.buf;
        int64_t *s = (int64_t *)start.buf, *e = (int64_t *)end.buf, *c = (int64_t *)cid.buf;
        uint64_t *lt = (uint64_t *)t.buf;
        Py_ssize_t pos = 0, k = 0, at = 0;
        int status = 0;
        Py_BEGIN_ALLOW_THREADS
        while (pos < n) {
            if (n - pos < 11) {
                status = 1;
                at = pos;
                break;
            }
            const uint64_t length = le64(buf + pos + 1);
            o[k] = buf[pos];
            s[k] = pos;
            c[k] = (int64_t)buf[pos + 9] | ((int64_t)buf[pos + 10] << 8);
            lt[k] = 0;
            if (buf[pos] == OP_MESSAGE) {
                if (n - pos < 23) {
                    status = length <= (uint64_t)(n - pos - 9) && pos + 9 + (Py_ssize_t)length == n ? 3 : 1;
                    at = pos;
                    break;
                }
                lt[k] = le64(buf + pos + 15);
            }
            if (length > (uint64_t)(n - pos - 9)) {
                e[k++] = n;
                status = 2;
                at = pos;
                break;
            }
            pos += 9 + (Py_ssize_t)length;
            e[k++] = pos;
        }
        Py_END_ALLOW_THREADS
        out = Py_BuildValue("nin", k, status, at);
    }
    PyBuffer_Release(&b);
    PyBuffer_Release(&op);
    PyBuffer_Release(&start);
    PyBuffer_Release(&end);
    PyBuffer_Release(&cid);
    PyBuffer_Release(&t);
    return out;
}

static PyMethodDef methods[] = {
    {"record_heads", py_record_heads, METH_VARARGS,
     "record_heads(buf, op, start, end, cid, t) -> (records, status, at): the record heads of a chunk, see the C"},
    {NULL, NULL, 0, NULL}};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_scan", "The record heads of an MCAP chunk "
                                    "(see pipeline.io.container.record_heads).", -1, methods, NULL, NULL, NULL, NULL};

PyMODINIT_FUNC PyInit__scan(void) { return PyModule_Create(&module); }

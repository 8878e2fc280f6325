// The robot model's per-frame Pinocchio passes over a batch of frames, in one call (pipeline.robot.passes).
//
// Called from Python, one frame's computeAllTerms costs ~9-11 us and each accessor of its Data another 1-1.5 us;
// here the loop over the frames, the passes and the copies into the caller's arrays run in C++ with the GIL
// released. The model is the caller's own pinocchio.Model (boost.python's converter of pin's bindings, which must
// be imported first), so every contact frame, mass scale and body inertia applied from Python is in it; the
// algorithms are libpinocchio_default's explicit instantiations, the very code the Python bindings call, so the
// values are the same bits as the per-frame Python loop they replace (tests/pipeline/robot/test_passes.py).
//
// The arrays are passed as C-contiguous float64 / int64 buffers, allocated by the caller; sizes are checked here
// and a mismatch raises ValueError (the Python wrapper shapes them, so that is a programming error, not bad input).

#include <Python.h>

#include <boost/python.hpp>
#include <mutex>
#include <string>

#include <pinocchio/algorithm/check-data.hpp>
#include <pinocchio/algorithm/compute-all-terms.hpp>
#include <pinocchio/algorithm/crba.hpp>
#include <pinocchio/algorithm/frames.hpp>
#include <pinocchio/algorithm/jacobian.hpp>
#include <pinocchio/algorithm/kinematics.hpp>
#include <pinocchio/algorithm/rnea.hpp>
#include <pinocchio/multibody.hpp>

namespace bp = boost::python;
using pinocchio::Data;
using pinocchio::Model;
using RowMajor = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
using RefVec = Eigen::Ref<const Eigen::VectorXd>;

namespace {

[[noreturn]] void value_error(const std::string &msg) {
  PyErr_SetString(PyExc_ValueError, msg.c_str());
  bp::throw_error_already_set();
  throw 0;  // not reached: throw_error_already_set throws
}

// a * b * c for the sizes of a call, a ValueError if one is negative or the product overflows a buffer's length
Py_ssize_t product(Py_ssize_t a, Py_ssize_t b, Py_ssize_t c = 1) {
  Py_ssize_t ab = 0, abc = 0;
  if (a < 0 || b < 0 || c < 0 || __builtin_mul_overflow(a, b, &ab) || __builtin_mul_overflow(ab, c, &abc) ||
      abc > PY_SSIZE_T_MAX / 8)
    value_error("sizes out of range");
  return abc;
}

// The Data must be the model's (pinocchio's checkData: its sizes, frames and joints; a Data made before a frame was
// added, or one of another model with the same nv, would be written past its ends)
void check_data(const Model &model, const Data &data, const char *what) {
  if (!pinocchio::checkData(model, data)) value_error(std::string(what) + ": a Data of another model");
}

// M's lower half from its upper one (crba and computeAllTerms fill the upper)
void symmetrize(Eigen::MatrixXd &M) {
  M.triangularView<Eigen::StrictlyLower>() = M.transpose().triangularView<Eigen::StrictlyLower>();
}

// A C-contiguous buffer of `count` items of `format` ("d" or "q"), writable if asked; released on scope exit.
class Buffer {
 public:
  Buffer(const bp::object &obj, Py_ssize_t count, const char *format, bool writable, const char *what) {
    int flags = PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | (writable ? PyBUF_WRITABLE : 0);
    if (PyObject_GetBuffer(obj.ptr(), &view_, flags) != 0) bp::throw_error_already_set();
    held_ = true;
    const char *f = view_.format ? view_.format : "B";
    if (f[0] == '<' || f[0] == '=' || f[0] == '@') ++f;
    bool same = std::string(f) == format || (std::string(format) == "q" && std::string(f) == "l" &&
                                              view_.itemsize == 8);
    if (!same || view_.len != count * view_.itemsize) {
      std::string msg = std::string(what) + ": expected " + std::to_string(count) + " items of format '" + format +
                        "', got " + std::to_string(view_.itemsize ? view_.len / view_.itemsize : 0) + " of '" +
                        (view_.format ? view_.format : "B") + "'";
      PyBuffer_Release(&view_);  // a throwing constructor runs no destructor
      held_ = false;
      value_error(msg);
    }
  }
  ~Buffer() {
    if (held_) PyBuffer_Release(&view_);
  }
  Buffer(const Buffer &) = delete;
  Buffer &operator=(const Buffer &) = delete;
  double *d() const { return static_cast<double *>(view_.buf); }
  const long long *q() const { return static_cast<const long long *>(view_.buf); }

 private:
  Py_buffer view_{};
  bool held_ = false;
};

class ReleaseGil {
 public:
  ReleaseGil() : state_(PyEval_SaveThread()) {}
  ~ReleaseGil() { PyEval_RestoreThread(state_); }

 private:
  PyThreadState *state_;
};

// The pinocchio.Model it was made from (kept alive) and one Data of its own, used under a lock. The Data is made by
// pin's bindings (model.createData()) and owned as a Python object: no pinocchio object is allocated or freed by this
// file's code, whose Eigen allocator settings might differ from libpinocchio's (they do under AddressSanitizer,
// which makes Eigen align by hand: a Data freed here that the library allocated was a heap overflow).
class ModelPass {
 public:
  explicit ModelPass(bp::object model)
      : owner_(model),
        model_(bp::extract<Model &>(owner_)),  // a TypeError for anything but a pinocchio.Model
        data_owner_(owner_.attr("createData")()),
        data_(bp::extract<Data &>(data_owner_)) {}

  int nq() const { return model_.nq; }
  int nv() const { return model_.nv; }

  // Per frame i of q (F, nq), v (F, nv): computeAllTerms, then M (F, nv, nv) (both halves, the lower from the
  // upper), h = nle (F, nv), the joint Jacobians data.J (F, 6, nv) if `jacobians`, and for each joint j of
  // `joints` (J,) its placement oMi[j] as a homogeneous matrix H (F, J, 4, 4) and its spatial drift a[j]
  // (linear, angular) A (F, J, 6).
  void terms(Py_ssize_t F, const bp::object &q, const bp::object &v, Py_ssize_t nj, const bp::object &joints,
             bool jacobians, const bp::object &M, const bp::object &h, const bp::object &J, const bp::object &H,
             const bp::object &A) {
    const Py_ssize_t nq = model_.nq, nv = model_.nv;
    check_data(model_, data_, "terms");  // the model changed since the pass was made
    Buffer bq(q, product(F, nq), "d", false, "q"), bv(v, product(F, nv), "d", false, "v");
    Buffer bj(joints, product(nj, 1), "q", false, "joints");
    Buffer bM(M, product(F, nv, nv), "d", true, "M"), bh(h, product(F, nv), "d", true, "h");
    Buffer bJ(J, jacobians ? product(F, 6, nv) : 0, "d", true, "J");
    Buffer bH(H, product(F, nj, 16), "d", true, "H"), bA(A, product(F, nj, 6), "d", true, "A");
    for (Py_ssize_t s = 0; s < nj; ++s) {
      if (bj.q()[s] < 0 || bj.q()[s] >= model_.njoints) {
        value_error("terms: joint index " + std::to_string(bj.q()[s]) + " out of range");
      }
    }
    ReleaseGil nogil;
    std::lock_guard<std::mutex> lock(mutex_);
    for (Py_ssize_t i = 0; i < F; ++i) {
      Eigen::Map<const Eigen::VectorXd> qi(bq.d() + i * nq, nq), vi(bv.d() + i * nv, nv);
      pinocchio::computeAllTerms(model_, data_, RefVec(qi), RefVec(vi));
      symmetrize(data_.M);
      Eigen::Map<RowMajor>(bM.d() + i * nv * nv, nv, nv) = data_.M;
      Eigen::Map<Eigen::VectorXd>(bh.d() + i * nv, nv) = data_.nle;
      if (jacobians) Eigen::Map<RowMajor>(bJ.d() + i * 6 * nv, 6, nv) = data_.J;
      for (Py_ssize_t s = 0; s < nj; ++s) {
        const auto j = static_cast<pinocchio::JointIndex>(bj.q()[s]);
        Eigen::Map<Eigen::Matrix<double, 4, 4, Eigen::RowMajor>>(bH.d() + (i * nj + s) * 16) =
            data_.oMi[j].toHomogeneousMatrix();
        Eigen::Map<Eigen::Matrix<double, 6, 1>>(bA.d() + (i * nj + s) * 6) = data_.a[j].toVector();
      }
    }
  }

  // C v and C^T v (F, nv) per frame, with C Pinocchio's Coriolis matrix (computeCoriolisMatrix).
  void coriolis(Py_ssize_t F, const bp::object &q, const bp::object &v, const bp::object &Cv,
                const bp::object &CTv) {
    const Py_ssize_t nq = model_.nq, nv = model_.nv;
    check_data(model_, data_, "coriolis");
    Buffer bq(q, product(F, nq), "d", false, "q"), bv(v, product(F, nv), "d", false, "v");
    Buffer bCv(Cv, product(F, nv), "d", true, "Cv"), bCTv(CTv, product(F, nv), "d", true, "CTv");
    ReleaseGil nogil;
    std::lock_guard<std::mutex> lock(mutex_);
    for (Py_ssize_t i = 0; i < F; ++i) {
      Eigen::Map<const Eigen::VectorXd> qi(bq.d() + i * nq, nq), vi(bv.d() + i * nv, nv);
      const Eigen::MatrixXd &C = pinocchio::computeCoriolisMatrix(model_, data_, RefVec(qi), RefVec(vi));
      Eigen::Map<Eigen::VectorXd>(bCv.d() + i * nv, nv).noalias() = C * vi;
      Eigen::Map<Eigen::VectorXd>(bCTv.d() + i * nv, nv).noalias() = C.transpose() * vi;
    }
  }

 private:
  bp::object owner_;
  Model &model_;
  bp::object data_owner_;
  Data &data_;
  std::mutex mutex_;
};

// One frame's M, h, J_C and Jdot_C v as RobotModel.frame_dynamics computed them from Python, with the same calls in
// the same order on the caller's own Data (which the controller reads after it, e.g. the frame placements): crba
// (its upper half; the lower from it), nonLinearEffects, forwardKinematics with zero qdd, computeJointJacobians,
// updateFramePlacements; then per contact (frame id, 3 or 6 rows) the rows of its LOCAL_WORLD_ALIGNED frame Jacobian
// into J (m, nv) and its classical linear acceleration (and, for a 6-row frame, its angular one) into d (m,).
void frame_terms(const bp::object &model_obj, const bp::object &data_obj, const bp::object &q, const bp::object &v,
                 Py_ssize_t n, const bp::object &frames, const bp::object &rows, Py_ssize_t m, const bp::object &M,
                 const bp::object &h, const bp::object &J, const bp::object &d) {
  const Model &model = bp::extract<const Model &>(model_obj);
  Data &data = bp::extract<Data &>(data_obj);
  const Py_ssize_t nq = model.nq, nv = model.nv;
  check_data(model, data, "frame_terms");
  Buffer bq(q, nq, "d", false, "q"), bv(v, nv, "d", false, "v"), bf(frames, product(n, 1), "q", false, "frames");
  Buffer br(rows, n, "q", false, "rows");
  Buffer bM(M, product(nv, nv), "d", true, "M"), bh(h, nv, "d", true, "h"), bJ(J, product(m, nv), "d", true, "J");
  Buffer bd(d, product(m, 1), "d", true, "d");
  Py_ssize_t total = 0;
  for (Py_ssize_t c = 0; c < n; ++c) {
    const long long f = bf.q()[c], r = br.q()[c];
    if (f < 0 || f >= static_cast<long long>(model.nframes) || (r != 3 && r != 6)) {
      value_error("frame_terms: a frame index out of range or a row count not 3 or 6");
    }
    total += r;
  }
  if (total != m) {
    value_error("frame_terms: the contacts' rows do not add up to m");
  }
  Eigen::Map<const Eigen::VectorXd> qi(bq.d(), nq), vi(bv.d(), nv);
  const Eigen::VectorXd zero = Eigen::VectorXd::Zero(nv);
  pinocchio::crba(model, data, RefVec(qi), pinocchio::Convention::LOCAL);
  symmetrize(data.M);  // in the Data too, as pin's Python crba leaves it
  Eigen::Map<RowMajor>(bM.d(), nv, nv) = data.M;
  Eigen::Map<Eigen::VectorXd>(bh.d(), nv) = pinocchio::nonLinearEffects(model, data, RefVec(qi), RefVec(vi));
  pinocchio::forwardKinematics(model, data, RefVec(qi), RefVec(vi), RefVec(zero));
  pinocchio::computeJointJacobians(model, data, RefVec(qi));
  pinocchio::updateFramePlacements(model, data);
  Eigen::Map<RowMajor> Jo(bJ.d(), m, nv);
  Eigen::Map<Eigen::VectorXd> dout(bd.d(), m);
  pinocchio::Data::Matrix6x Jf(6, nv);
  Py_ssize_t row = 0;
  for (Py_ssize_t c = 0; c < n; ++c) {
    const auto fid = static_cast<pinocchio::FrameIndex>(bf.q()[c]);
    const Py_ssize_t r = static_cast<Py_ssize_t>(br.q()[c]);
    Jf.setZero();
    pinocchio::getFrameJacobian(model, data, fid, pinocchio::LOCAL_WORLD_ALIGNED, Jf);
    Jo.middleRows(row, r) = Jf.topRows(r);
    dout.segment<3>(row) =
        pinocchio::getFrameClassicalAcceleration(model, data, fid, pinocchio::LOCAL_WORLD_ALIGNED).linear();
    if (r == 6)
      dout.segment<3>(row + 3) =
          pinocchio::getFrameAcceleration(model, data, fid, pinocchio::LOCAL_WORLD_ALIGNED).angular();
    row += r;
  }
}

// The world placements data.oMf of `frames` (n,) as homogeneous matrices H (n, 4, 4), as the Data holds them (no
// kinematics recomputed: those of the last pass over it).
void placements(const bp::object &model_obj, const bp::object &data_obj, Py_ssize_t n, const bp::object &frames,
                const bp::object &H) {
  const Model &model = bp::extract<const Model &>(model_obj);
  const Data &data = bp::extract<const Data &>(data_obj);
  check_data(model, data, "placements");
  Buffer bf(frames, product(n, 1), "q", false, "frames"), bH(H, product(n, 16), "d", true, "H");
  for (Py_ssize_t c = 0; c < n; ++c) {
    const long long f = bf.q()[c];
    if (f < 0 || f >= static_cast<long long>(model.nframes)) {
      value_error("placements: a frame index out of range");
    }
    Eigen::Map<Eigen::Matrix<double, 4, 4, Eigen::RowMajor>>(bH.d() + c * 16) =
        data.oMf[static_cast<pinocchio::FrameIndex>(f)].toHomogeneousMatrix();
  }
}

}  // namespace

BOOST_PYTHON_MODULE(_model_pass) {
  bp::class_<ModelPass, boost::noncopyable>("ModelPass", bp::init<bp::object>(bp::args("model")))
      .add_property("nq", &ModelPass::nq)
      .add_property("nv", &ModelPass::nv)
      .def("terms", &ModelPass::terms)
      .def("coriolis", &ModelPass::coriolis);
  bp::def("frame_terms", &frame_terms);
  bp::def("placements", &placements);
}

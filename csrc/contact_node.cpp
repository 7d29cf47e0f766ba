// One node of rh_ddp.legged.ContactDynamics (the path through Pinocchio's constraint dynamics) in one compiled call.
//
// x = [q; v], u -> x' = [integrate(q, dt v); v + dt a],  a = constraintDynamics(q, v, tau = B u)
// and the Jacobians in tangent coordinates
//   f_x = [[D0, dt D1], [dt a_q, I + dt a_v]],  f_u = [0; dt a_tau B],  D0, D1 = dIntegrate(q, dt v) (ARG0, ARG1),
// exactly what the Python methods compute, from the same Pinocchio routines: the per-call Python overhead
// (argument checks, splits, copies, the wrappers' conversions) is what this saves.
//
// The pinocchio::Model is the Python object's own and the rigid constraint models are copied from the Python ones
// (both found through the boost::python converters that Pinocchio's bindings registered), so this module links the
// libboost_python and libpinocchio_default that the pin wheel ships and is only valid beside the Pinocchio it was
// compiled against: rh_ddp/compiled.py checks PINOCCHIO_VERSION (below) against pin.__version__ before using it.
// The algorithms themselves are the library's (csrc/definitions_in_libpinocchio says why and how).
//
// Arrays cross as buffers (float64, C-contiguous, checked here); a call returns False when an input is not a
// 1-D such array of the right length or holds NaN/Inf, and the caller then raises the Python path's error.
// Not thread-safe: a node owns one pinocchio::Data, as ContactDynamics does.

#define PY_SSIZE_T_CLEAN
#include <Python.h>

#include <boost/python/converter/registered.hpp>
#include <boost/python/converter/from_python.hpp>
#include <boost/python/errors.hpp>

#include <pinocchio/algorithm/constrained-dynamics-derivatives.hpp>
#include <pinocchio/algorithm/constrained-dynamics.hpp>
#include <pinocchio/algorithm/joint-configuration.hpp>
#include <pinocchio/multibody.hpp>

#include <cmath>
#include <exception>
#include <vector>

namespace bp = boost::python;

namespace {

using ConstraintModels = std::vector<pinocchio::RigidConstraintModel>;
using ConstraintDatas = std::vector<pinocchio::RigidConstraintData>;
using RowMatrix = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;

struct Node {
  PyObject *model_object;  // a reference held so that *model outlives the node
  const pinocchio::Model *model;
  ConstraintModels constraints;  // copies: the mode's constraint models never change after construction
  ConstraintDatas datas;
  pinocchio::Data data;
  RowMatrix B;
  double dt;
  Eigen::VectorXd q, v, tau, dq;  // workspaces of the exact types libpinocchio_default instantiates
  Eigen::MatrixXd D0, D1;
  // the derivatives' outputs, column-major: the overload that libpinocchio_default exports (the one writing into
  // data.ddq_dq & co., row-major, is only inline in the headers, and we do not compile the algorithm ourselves)
  Eigen::MatrixXd a_q, a_v, a_tau, l_q, l_v, l_tau;
  pinocchio::ProximalSettings settings;  // the defaults, as the Python bindings use them

  Node(PyObject *obj, const pinocchio::Model &m, const ConstraintModels &cms, const RowMatrix &b, double step)
      : model_object(obj), model(&m), constraints(cms), data(m), B(b), dt(step), q(m.nq), v(m.nv), tau(m.nv),
        dq(m.nv), D0(m.nv, m.nv), D1(m.nv, m.nv),
        a_q(m.nv, m.nv), a_v(m.nv, m.nv), a_tau(m.nv, m.nv) {
    Py_INCREF(model_object);
    // dIntegrate writes each joint's diagonal block only: the rest stays zero from here on
    D0.setZero();
    D1.setZero();
    for (const auto &cm : constraints) datas.push_back(pinocchio::RigidConstraintData(cm));
    pinocchio::initConstraintDynamics(*model, data, constraints, datas);
  }
  ~Node() { Py_DECREF(model_object); }
};

const char *const kCapsule = "rh_ddp._contact_node.Node";

void destroy(PyObject *capsule) {
  delete static_cast<Node *>(PyCapsule_GetPointer(capsule, kCapsule));
}

// A float64 C-contiguous buffer of exactly n numbers (an output: writable, any shape; an input: 1-D), else ok is
// false with no Python error set.
struct Buffer {
  Py_buffer view{};
  bool ok = false;
  Buffer(PyObject *obj, Py_ssize_t n, bool writable) {
    int flags = PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | (writable ? PyBUF_WRITABLE : 0);
    if (PyObject_GetBuffer(obj, &view, flags) != 0) {
      PyErr_Clear();
      return;
    }
    ok = view.itemsize == 8 && view.format != nullptr && view.format[0] == 'd' && view.format[1] == '\0' &&
         view.len == n * 8 && (writable || view.ndim == 1);
  }
  ~Buffer() {
    if (view.obj != nullptr) PyBuffer_Release(&view);
  }
  double *data() const { return static_cast<double *>(view.buf); }
};

bool all_finite(const double *p, Py_ssize_t n) {
  for (Py_ssize_t i = 0; i < n; ++i)
    if (!std::isfinite(p[i])) return false;
  return true;
}

Node *node_of(PyObject *capsule) { return static_cast<Node *>(PyCapsule_GetPointer(capsule, kCapsule)); }

// Reads x and u into the node's workspaces and computes tau = B u and a; false if x or u is not valid.
bool load(Node &n, PyObject *x_obj, PyObject *u_obj) {
  const auto nq = n.model->nq, nv = n.model->nv;
  Buffer x(x_obj, nq + nv, false), u(u_obj, n.B.cols(), false);
  if (!x.ok || !u.ok || !all_finite(x.data(), nq + nv) || !all_finite(u.data(), n.B.cols())) return false;
  n.q = Eigen::Map<const Eigen::VectorXd>(x.data(), nq);
  n.v = Eigen::Map<const Eigen::VectorXd>(x.data() + nq, nv);
  n.tau.noalias() = n.B * Eigen::Map<const Eigen::VectorXd>(u.data(), n.B.cols());
  pinocchio::constraintDynamics(*n.model, n.data, n.q, n.v, n.tau, n.constraints, n.datas);
  return true;
}

void write_next(Node &n, double *out) {
  const auto nq = n.model->nq, nv = n.model->nv;
  n.dq = n.dt * n.v;
  Eigen::Map<Eigen::VectorXd> q_next(out, nq);
  pinocchio::integrate(*n.model, n.q, n.dq, q_next);
  Eigen::Map<Eigen::VectorXd>(out + nq, nv) = n.v + n.dt * n.data.ddq;
}

void write_jacobians(Node &n, double *fx_out, double *fu_out) {
  const auto nv = n.model->nv;
  const auto nu = n.B.cols();
  const auto nc = n.data.lambda_c.size();  // set by constraintDynamics in load(); resize is free once sized
  n.l_q.resize(nc, nv);
  n.l_v.resize(nc, nv);
  n.l_tau.resize(nc, nv);
  pinocchio::computeConstraintDynamicsDerivatives(*n.model, n.data, n.constraints, n.datas, n.settings, n.a_q, n.a_v,
                                                  n.a_tau, n.l_q, n.l_v, n.l_tau);
  n.dq = n.dt * n.v;
  pinocchio::dIntegrate(*n.model, n.q, n.dq, n.D0, pinocchio::ARG0);
  pinocchio::dIntegrate(*n.model, n.q, n.dq, n.D1, pinocchio::ARG1);
  Eigen::Map<RowMatrix> fx(fx_out, 2 * nv, 2 * nv), fu(fu_out, 2 * nv, nu);
  fx.topLeftCorner(nv, nv) = n.D0;
  fx.topRightCorner(nv, nv) = n.dt * n.D1;
  fx.bottomLeftCorner(nv, nv) = n.dt * n.a_q;
  fx.bottomRightCorner(nv, nv) = n.dt * n.a_v;
  fx.bottomRightCorner(nv, nv).diagonal().array() += 1.0;
  fu.topRows(nv).setZero();
  fu.bottomRows(nv).noalias() = n.dt * (n.a_tau * n.B);
}

// make(model, constraint_models, B, dt) -> capsule
PyObject *make(PyObject *, PyObject *args) {
  PyObject *model_obj, *cms_obj, *b_obj;
  double dt;
  if (!PyArg_ParseTuple(args, "OOOd", &model_obj, &cms_obj, &b_obj, &dt)) return nullptr;
  try {
    void *model_ptr = bp::converter::get_lvalue_from_python(
        model_obj, bp::converter::registered<pinocchio::Model>::converters);
    void *cms_ptr = bp::converter::get_lvalue_from_python(
        cms_obj, bp::converter::registered<ConstraintModels>::converters);
    if (model_ptr == nullptr || cms_ptr == nullptr) {
      PyErr_Clear();
      PyErr_SetString(PyExc_TypeError, "make() needs a pinocchio.Model and a StdVec_RigidConstraintModel");
      return nullptr;
    }
    const pinocchio::Model &m = *static_cast<const pinocchio::Model *>(model_ptr);
    const ConstraintModels &constraint_models = *static_cast<const ConstraintModels *>(cms_ptr);
    Py_buffer view;
    if (PyObject_GetBuffer(b_obj, &view, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | PyBUF_ND) != 0) return nullptr;
    bool shaped = view.ndim == 2 && view.shape[0] == m.nv && view.format[0] == 'd' && view.format[1] == '\0';
    RowMatrix B;
    if (shaped) B = Eigen::Map<const RowMatrix>(static_cast<double *>(view.buf), view.shape[0], view.shape[1]);
    PyBuffer_Release(&view);
    if (!shaped) {
      PyErr_SetString(PyExc_ValueError, "B must be a float64 (nv, nu) C-contiguous array");
      return nullptr;
    }
    Node *node = new Node(model_obj, m, constraint_models, B, dt);
    PyObject *capsule = PyCapsule_New(node, kCapsule, destroy);
    if (capsule == nullptr) delete node;
    return capsule;
  } catch (const bp::error_already_set &) {
    return nullptr;
  } catch (const std::exception &e) {
    PyErr_SetString(PyExc_RuntimeError, e.what());
    return nullptr;
  }
}

// step(node, x, u, out) -> bool: out = x'
PyObject *step(PyObject *, PyObject *const *args, Py_ssize_t nargs) {
  if (nargs != 4) {
    PyErr_SetString(PyExc_TypeError, "step(node, x, u, out)");
    return nullptr;
  }
  Node *n = node_of(args[0]);
  if (n == nullptr) return nullptr;
  try {
    Buffer out(args[3], n->model->nq + n->model->nv, true);
    if (!out.ok) {
      PyErr_SetString(PyExc_ValueError, "out must be a writable float64 array of nx numbers");
      return nullptr;
    }
    if (!load(*n, args[1], args[2])) Py_RETURN_FALSE;
    write_next(*n, out.data());
  } catch (const std::exception &e) {
    PyErr_SetString(PyExc_RuntimeError, e.what());
    return nullptr;
  }
  Py_RETURN_TRUE;
}

// jacobians(node, x, u, f_x, f_u) -> bool
PyObject *jacobians(PyObject *, PyObject *const *args, Py_ssize_t nargs) {
  if (nargs != 5) {
    PyErr_SetString(PyExc_TypeError, "jacobians(node, x, u, f_x, f_u)");
    return nullptr;
  }
  Node *n = node_of(args[0]);
  if (n == nullptr) return nullptr;
  const auto nv = n->model->nv;
  try {
    Buffer fx(args[3], 4 * nv * nv, true), fu(args[4], 2 * nv * n->B.cols(), true);
    if (!fx.ok || !fu.ok) {
      PyErr_SetString(PyExc_ValueError, "f_x, f_u must be writable float64 (ndx, ndx) and (ndx, nu) arrays");
      return nullptr;
    }
    if (!load(*n, args[1], args[2])) Py_RETURN_FALSE;
    write_jacobians(*n, fx.data(), fu.data());
  } catch (const std::exception &e) {
    PyErr_SetString(PyExc_RuntimeError, e.what());
    return nullptr;
  }
  Py_RETURN_TRUE;
}

PyMethodDef methods[] = {
    {"make", make, METH_VARARGS, "make(model, constraint_models, B, dt) -> node"},
    {"step", reinterpret_cast<PyCFunction>(reinterpret_cast<void (*)()>(step)), METH_FASTCALL,
     "step(node, x, u, out) -> bool: out = x' (False: x or u not finite float64 arrays of the right length)"},
    {"jacobians", reinterpret_cast<PyCFunction>(reinterpret_cast<void (*)()>(jacobians)), METH_FASTCALL,
     "jacobians(node, x, u, f_x, f_u) -> bool"},
    {nullptr, nullptr, 0, nullptr}};

PyModuleDef module = {PyModuleDef_HEAD_INIT, "_contact_node", "One ContactDynamics node in one compiled call.", -1,
                      methods};

}  // namespace

PyMODINIT_FUNC PyInit__contact_node() {
  PyObject *m = PyModule_Create(&module);
  if (m == nullptr) return nullptr;
  if (PyModule_AddStringConstant(m, "PINOCCHIO_VERSION", PINOCCHIO_VERSION) != 0 ||
      PyModule_AddStringConstant(m, "BOOST_VERSION", BOOST_LIB_VERSION) != 0) {
    Py_DECREF(m);
    return nullptr;
  }
  return m;
}

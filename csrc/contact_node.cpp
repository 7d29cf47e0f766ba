// One node of rh_ddp.legged.ContactDynamics (the path through Pinocchio's constraint dynamics) in one compiled call.
//
// x = [q; v], u -> x' = [integrate(q, dt v); v + dt a],  a = constraintDynamics(q, v, tau = B u)
// and the Jacobians in tangent coordinates
//   f_x = [[D0, dt D1], [dt a_q, I + dt a_v]],  f_u = [0; dt a_tau B],  D0, D1 = dIntegrate(q, dt v) (ARG0, ARG1),
// exactly what the Python methods compute, from the same Pinocchio routines: the per-call Python overhead
// (argument checks, splits, copies, the wrappers' conversions) is what this saves.
// The planar contacts (rh_ddp.legged._PointContactRows with fixed rows) have their own node below (RowsNode,
// make_rows / rows_step / rows_jacobians): the same x', f_x, f_u with v' and its derivatives from that class's KKT
// system on the kept world rows instead of constraintDynamics.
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

#include <pinocchio/algorithm/compute-all-terms.hpp>
#include <pinocchio/algorithm/constrained-dynamics-derivatives.hpp>
#include <pinocchio/algorithm/constrained-dynamics.hpp>
#include <pinocchio/algorithm/frames-derivatives.hpp>
#include <pinocchio/algorithm/frames.hpp>
#include <pinocchio/algorithm/jacobian.hpp>
#include <pinocchio/algorithm/joint-configuration.hpp>
#include <pinocchio/algorithm/kinematics.hpp>
#include <pinocchio/algorithm/rnea-derivatives.hpp>
#include <pinocchio/multibody.hpp>

#include <Eigen/LU>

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

// ---- point contacts by fixed world rows (rh_ddp.legged._PointContactRows, planar contacts) ---------------------
//
// The same maths as the Python class, step for step and with the same Pinocchio routines (its docstrings state it):
//   forward:  M v' - J^T lam = tau - h,  J v' = -gamma,  gamma = Jdot v + Kd J v + Kp (p - anchor)  on the kept
//             world rows of each point (J: the LOCAL_WORLD_ALIGNED frame Jacobian's rows), M and h from
//             computeAllTerms, solved densely (the Python path: forwardDynamics(J, gamma));
//   derivatives: the implicit-function theorem on R1 = RNEA(q, v, v') - J^T lam - tau, R2 = c(q, v, v') + Kd J v
//             + Kp (p - anchor), [[M, -J^T], [J, 0]] [d v'; d lam] = -[dR1; dR2], where dR1 comes from
//             computeRNEADerivatives with lam as external forces held in the parent joints' frames plus the term
//             that holds them in world axes instead, and dR2 from getFrameAccelerationDerivatives in LOCAL rotated
//             to world axes.
// The rows are fixed at construction (independent planar contacts); Solo8's rows, chosen per call, stay in Python.

struct RowsNode {
  PyObject *model_object;
  const pinocchio::Model *model;
  pinocchio::Data data;
  std::vector<pinocchio::FrameIndex> frames;
  std::vector<pinocchio::JointIndex> parents;
  std::vector<Eigen::Matrix3d> point_skews;  // [r]x of each point r in its parent joint's frame
  std::vector<int> axes;                     // the kept world rows of every point (0, 1, 2 = x, y, z)
  bool anchored;
  Eigen::VectorXd target;  // the anchors' kept rows, stacked (nc,)
  double Kp, Kd, dt;
  RowMatrix B;
  Eigen::Index nc;
  Eigen::VectorXd q, v, tau, dq, gamma, a, lam;
  Eigen::MatrixXd J, D0, D1, kkt, rhs, term, a_q, a_v, a_tau;
  pinocchio::Data::Matrix6x J6, v_dq, a_dq, a_dv, a_da;
  Eigen::Matrix<double, 3, Eigen::Dynamic> dF, c_dq, c_dv, vel_dq, acc_dq, acc_dv;  // workspaces: no allocation
  Eigen::RowVectorXd r2_q;                                                           // per call
  Eigen::MatrixXd sol;
  Eigen::VectorXd rhs_forward, sol_forward;
  pinocchio::container::aligned_vector<pinocchio::Force> fext;
  std::vector<Eigen::Vector3d> local_forces;
  Eigen::PartialPivLU<Eigen::MatrixXd> lu;

  RowsNode(PyObject *obj, const pinocchio::Model &m, const std::vector<pinocchio::FrameIndex> &fids,
           const std::vector<int> &kept, const double *anchor_points, double kp, double kd, const RowMatrix &b,
           double step)
      : model_object(obj), model(&m), data(m), frames(fids), axes(kept), anchored(anchor_points != nullptr),
        Kp(kp), Kd(kd), dt(step), B(b), nc(static_cast<Eigen::Index>(fids.size() * kept.size())), q(m.nq), v(m.nv),
        tau(m.nv), dq(m.nv), gamma(nc), a(m.nv), lam(nc), J(nc, m.nv),
        D0(Eigen::MatrixXd::Zero(m.nv, m.nv)), D1(Eigen::MatrixXd::Zero(m.nv, m.nv)), kkt(m.nv + nc, m.nv + nc),
        rhs(m.nv + nc, 3 * m.nv), term(m.nv, m.nv), a_q(m.nv, m.nv), a_v(m.nv, m.nv), a_tau(m.nv, m.nv),
        J6(6, m.nv), v_dq(6, m.nv), a_dq(6, m.nv), a_dv(6, m.nv), a_da(6, m.nv), dF(3, m.nv), c_dq(3, m.nv),
        c_dv(3, m.nv), vel_dq(3, m.nv), acc_dq(3, m.nv), acc_dv(3, m.nv), r2_q(m.nv), sol(m.nv + nc, 3 * m.nv),
        rhs_forward(m.nv + nc), sol_forward(m.nv + nc),
        fext(m.njoints, pinocchio::Force::Zero()), local_forces(fids.size(), Eigen::Vector3d::Zero()) {
    Py_INCREF(model_object);
    target.setZero(nc);
    for (std::size_t i = 0; i < frames.size(); ++i) {
      const auto &frame = m.frames[frames[i]];
      parents.push_back(frame.parentJoint);
      point_skews.push_back(pinocchio::skew(frame.placement.translation()));
      if (anchored)
        for (std::size_t k = 0; k < axes.size(); ++k)
          target[static_cast<Eigen::Index>(i * axes.size() + k)] = anchor_points[3 * i + axes[k]];
    }
  }
  ~RowsNode() { Py_DECREF(model_object); }
  Eigen::Index row(std::size_t i, std::size_t k) const { return static_cast<Eigen::Index>(i * axes.size() + k); }
};

const char *const kRowsCapsule = "rh_ddp._contact_node.RowsNode";

void destroy_rows(PyObject *capsule) {
  delete static_cast<RowsNode *>(PyCapsule_GetPointer(capsule, kRowsCapsule));
}

RowsNode *rows_node_of(PyObject *capsule) {
  return static_cast<RowsNode *>(PyCapsule_GetPointer(capsule, kRowsCapsule));
}

// _PointContactRows.forward: a, lam (and J) at (q, v, tau = B u); false if x or u is not valid.
bool rows_forward(RowsNode &n, PyObject *x_obj, PyObject *u_obj) {
  const pinocchio::Model &model = *n.model;
  const auto nq = model.nq, nv = model.nv;
  Buffer x(x_obj, nq + nv, false), u(u_obj, n.B.cols(), false);
  if (!x.ok || !u.ok || !all_finite(x.data(), nq + nv) || !all_finite(u.data(), n.B.cols())) return false;
  n.q = Eigen::Map<const Eigen::VectorXd>(x.data(), nq);
  n.v = Eigen::Map<const Eigen::VectorXd>(x.data() + nq, nv);
  n.tau.noalias() = n.B * Eigen::Map<const Eigen::VectorXd>(u.data(), n.B.cols());
  pinocchio::Data &data = n.data;
  // the placements, velocities, joint Jacobians, bias accelerations (v' = 0), M and h in one pass: the Python
  // path's forwardKinematics(q, v, 0) + computeJointJacobians leave the same kinematics, then forwardDynamics
  // recomputes all of it (computeAllTerms), which here is done once
  pinocchio::computeAllTerms(model, data, n.q, n.v);
  for (std::size_t i = 0; i < n.frames.size(); ++i) {
    n.J6.setZero();
    pinocchio::getFrameJacobian(model, data, n.frames[i], pinocchio::LOCAL_WORLD_ALIGNED, n.J6);
    for (std::size_t k = 0; k < n.axes.size(); ++k) n.J.row(n.row(i, k)) = n.J6.row(n.axes[k]);
  }
  n.gamma.noalias() = n.Kd * (n.J * n.v);
  for (std::size_t i = 0; i < n.frames.size(); ++i) {
    const Eigen::Vector3d classical =
        pinocchio::getFrameClassicalAcceleration(model, data, n.frames[i], pinocchio::LOCAL_WORLD_ALIGNED).linear();
    for (std::size_t k = 0; k < n.axes.size(); ++k) n.gamma[n.row(i, k)] += classical[n.axes[k]];
    if (n.anchored) {
      const Eigen::Vector3d p = pinocchio::updateFramePlacement(model, data, n.frames[i]).translation();
      for (std::size_t k = 0; k < n.axes.size(); ++k)
        n.gamma[n.row(i, k)] += n.Kp * (p[n.axes[k]] - n.target[n.row(i, k)]);
    }
  }
  // [[M, -J^T], [J, 0]] [a; lam] = [tau - h; -gamma]: what the Python path's forwardDynamics solves (by Cholesky
  // of M and of J M^-1 J^T), here by the LU that the derivatives use; the same numbers to rounding, without
  // compiling forwardDynamics and Pinocchio's joint-wise Cholesky into this module (7 s and 140 MB of its build)
  data.M.triangularView<Eigen::StrictlyLower>() = data.M.transpose().triangularView<Eigen::StrictlyLower>();
  n.kkt.setZero();
  n.kkt.topLeftCorner(nv, nv) = data.M;
  n.kkt.topRightCorner(nv, n.nc) = -n.J.transpose();
  n.kkt.bottomLeftCorner(n.nc, nv) = n.J;
  n.lu.compute(n.kkt);
  n.rhs_forward.head(nv) = n.tau - data.nle;
  n.rhs_forward.tail(n.nc) = -n.gamma;
  if ((n.lu.matrixLU().diagonal().array() == 0.0).any()) {  // singular contacts: NaN, reported by the rollout
    n.a.setConstant(std::nan(""));
    n.lam.setConstant(std::nan(""));
  } else {
    n.sol_forward = n.lu.solve(n.rhs_forward);
    n.a = n.sol_forward.head(nv);
    n.lam = n.sol_forward.tail(n.nc);
  }
  return true;
}

void rows_write_next(RowsNode &n, double *out) {
  const auto nq = n.model->nq, nv = n.model->nv;
  n.dq = n.dt * n.v;
  Eigen::Map<Eigen::VectorXd> q_next(out, nq);
  pinocchio::integrate(*n.model, n.q, n.dq, q_next);
  Eigen::Map<Eigen::VectorXd>(out + nq, nv) = n.v + n.dt * n.a;
}

// _PointContactRows.forward_derivatives after rows_forward, then the node's f_x, f_u as write_jacobians does.
void rows_write_jacobians(RowsNode &n, double *fx_out, double *fu_out) {
  const pinocchio::Model &model = *n.model;
  pinocchio::Data &data = n.data;
  const Eigen::Index nv = model.nv, nc = n.nc;
  const auto nu = n.B.cols();
  // the world forces as external forces on the parent joints, in their frames at q's placements
  for (const auto joint : n.parents) n.fext[joint].setZero();
  for (std::size_t i = 0; i < n.frames.size(); ++i) {
    Eigen::Vector3d world = Eigen::Vector3d::Zero();
    for (std::size_t k = 0; k < n.axes.size(); ++k) world[n.axes[k]] = n.lam[n.row(i, k)];
    const auto joint = n.parents[i];
    const Eigen::Vector3d F = data.oMi[joint].rotation().transpose() * world;
    n.local_forces[i] = F;
    n.fext[joint] = n.fext[joint] + pinocchio::Force(F, n.point_skews[i] * F);
  }
  pinocchio::computeRNEADerivatives(model, data, n.q, n.v, n.a, n.fext);  // data.dtau_dq, dtau_dv, M (upper)
  data.M.triangularView<Eigen::StrictlyLower>() = data.M.transpose().triangularView<Eigen::StrictlyLower>();
  // the term that holds each force fixed in world axes while its joint rotates: J_j^T [[F]x J_w; [r]x [F]x J_w]
  n.term.setZero();
  for (std::size_t i = 0; i < n.frames.size(); ++i) {
    n.J6.setZero();
    pinocchio::getJointJacobian(model, data, n.parents[i], pinocchio::LOCAL, n.J6);
    n.dF.noalias() = pinocchio::skew(n.local_forces[i]) * n.J6.bottomRows<3>();
    n.term.noalias() += n.J6.topRows<3>().transpose() * n.dF;
    n.c_dq.noalias() = n.point_skews[i] * n.dF;
    n.term.noalias() += n.J6.bottomRows<3>().transpose() * n.c_dq;
  }
  n.kkt.setZero();
  n.kkt.topLeftCorner(nv, nv) = data.M;
  n.kkt.topRightCorner(nv, nc) = -n.J.transpose();
  n.kkt.bottomLeftCorner(nc, nv) = n.J;
  n.rhs.setZero();
  n.rhs.block(0, 0, nv, nv) = n.term - data.dtau_dq;
  n.rhs.block(0, nv, nv, nv) = -data.dtau_dv;
  n.rhs.block(0, 2 * nv, nv, nv).setIdentity();
  // the kept rows of the points' world velocity and classical acceleration derivatives, from LOCAL ones:
  // c = a + w x nu, d(R y)/dq = R (dy/dq - [y]x J_w)
  for (std::size_t i = 0; i < n.frames.size(); ++i) {
    const auto f = n.frames[i];
    const Eigen::Matrix3d rotation = pinocchio::updateFramePlacement(model, data, f).rotation();
    n.v_dq.setZero();
    n.a_dq.setZero();
    n.a_dv.setZero();
    n.a_da.setZero();
    pinocchio::getFrameAccelerationDerivatives(model, data, f, pinocchio::LOCAL, n.v_dq, n.a_dq, n.a_dv, n.a_da);
    const pinocchio::Motion twist = pinocchio::getFrameVelocity(model, data, f, pinocchio::LOCAL);
    const Eigen::Matrix3d skew_nu = pinocchio::skew(twist.linear()), skew_omega = pinocchio::skew(twist.angular());
    const Eigen::Vector3d classical =
        pinocchio::getFrameAcceleration(model, data, f, pinocchio::LOCAL).linear() + skew_omega * twist.linear();
    const auto J_angular = n.a_da.bottomRows<3>();  // da/d(v') = d(nu)/dv = the LOCAL frame Jacobian
    n.c_dq = n.a_dq.topRows<3>();
    n.c_dq.noalias() += skew_omega * n.v_dq.topRows<3>();
    n.c_dq.noalias() -= skew_nu * n.v_dq.bottomRows<3>();
    n.c_dv = n.a_dv.topRows<3>();
    n.c_dv.noalias() += skew_omega * n.a_da.topRows<3>();
    n.c_dv.noalias() -= skew_nu * J_angular;
    n.dF = n.v_dq.topRows<3>();
    n.dF.noalias() -= skew_nu * J_angular;
    n.vel_dq.noalias() = rotation * n.dF;
    n.c_dq.noalias() -= pinocchio::skew(classical) * J_angular;
    n.acc_dq.noalias() = rotation * n.c_dq;
    n.acc_dv.noalias() = rotation * n.c_dv;
    const auto &vel_dq = n.vel_dq, &acc_dq = n.acc_dq, &acc_dv = n.acc_dv;
    for (std::size_t k = 0; k < n.axes.size(); ++k) {
      const auto r = n.row(i, k);
      const int axis = n.axes[k];
      // R2_q = acc_dq + Kd vel_dq + Kp J (no position term at velocity level), R2_v = acc_dv + Kd J
      n.r2_q = acc_dq.row(axis) + n.Kd * vel_dq.row(axis);
      if (n.anchored) n.r2_q += n.Kp * n.J.row(r);
      n.rhs.block(nv + r, 0, 1, nv) = -n.r2_q;
      n.rhs.block(nv + r, nv, 1, nv) = -(acc_dv.row(axis) + n.Kd * n.J.row(r));
    }
  }
  n.lu.compute(n.kkt);
  // an exactly singular KKT system (a kinematic singularity) gives NaN, as the Python path's LAPACK solve does
  if ((n.lu.matrixLU().diagonal().array() == 0.0).any()) {
    n.a_q.setConstant(std::nan(""));
    n.a_v.setConstant(std::nan(""));
    n.a_tau.setConstant(std::nan(""));
  } else {
    n.sol = n.lu.solve(n.rhs);
    n.a_q = n.sol.block(0, 0, nv, nv);
    n.a_v = n.sol.block(0, nv, nv, nv);
    n.a_tau = n.sol.block(0, 2 * nv, nv, nv);
  }
  n.dq = n.dt * n.v;
  pinocchio::dIntegrate(model, n.q, n.dq, n.D0, pinocchio::ARG0);
  pinocchio::dIntegrate(model, n.q, n.dq, n.D1, pinocchio::ARG1);
  Eigen::Map<RowMatrix> fx(fx_out, 2 * nv, 2 * nv), fu(fu_out, 2 * nv, nu);
  fx.topLeftCorner(nv, nv) = n.D0;
  fx.topRightCorner(nv, nv) = n.dt * n.D1;
  fx.bottomLeftCorner(nv, nv) = n.dt * n.a_q;
  fx.bottomRightCorner(nv, nv) = n.dt * n.a_v;
  fx.bottomRightCorner(nv, nv).diagonal().array() += 1.0;
  fu.topRows(nv).setZero();
  fu.bottomRows(nv).noalias() = n.dt * (n.a_tau * n.B);
}

bool read_ints(PyObject *seq, std::vector<long> &out) {
  PyObject *fast = PySequence_Fast(seq, "expected a sequence of integers");
  if (fast == nullptr) return false;
  const Py_ssize_t size = PySequence_Fast_GET_SIZE(fast);
  for (Py_ssize_t i = 0; i < size; ++i) {
    long value = PyLong_AsLong(PySequence_Fast_GET_ITEM(fast, i));
    if (value == -1 && PyErr_Occurred()) {
      Py_DECREF(fast);
      return false;
    }
    out.push_back(value);
  }
  Py_DECREF(fast);
  return true;
}

// make_rows(model, frame_ids, axes, anchors (n_frames, 3) or None, Kp, Kd, B, dt) -> capsule
PyObject *make_rows(PyObject *, PyObject *args) {
  PyObject *model_obj, *fids_obj, *axes_obj, *anchors_obj, *b_obj;
  double kp, kd, dt;
  if (!PyArg_ParseTuple(args, "OOOOddOd", &model_obj, &fids_obj, &axes_obj, &anchors_obj, &kp, &kd, &b_obj, &dt))
    return nullptr;
  try {
    void *model_ptr = bp::converter::get_lvalue_from_python(
        model_obj, bp::converter::registered<pinocchio::Model>::converters);
    if (model_ptr == nullptr) {
      PyErr_Clear();
      PyErr_SetString(PyExc_TypeError, "make_rows() needs a pinocchio.Model");
      return nullptr;
    }
    const pinocchio::Model &m = *static_cast<const pinocchio::Model *>(model_ptr);
    std::vector<long> fids_in, axes_in;
    if (!read_ints(fids_obj, fids_in) || !read_ints(axes_obj, axes_in)) return nullptr;
    std::vector<pinocchio::FrameIndex> fids;
    for (long f : fids_in) {
      if (f < 0 || f >= static_cast<long>(m.nframes)) {
        PyErr_SetString(PyExc_ValueError, "frame id out of range");
        return nullptr;
      }
      fids.push_back(static_cast<pinocchio::FrameIndex>(f));
    }
    std::vector<int> axes;
    for (long a : axes_in) {
      if (a < 0 || a > 2 || (!axes.empty() && a <= axes.back())) {
        PyErr_SetString(PyExc_ValueError, "axes must be increasing among 0, 1, 2");
        return nullptr;
      }
      axes.push_back(static_cast<int>(a));
    }
    if (fids.empty() || axes.empty()) {
      PyErr_SetString(PyExc_ValueError, "make_rows() needs at least one frame and one axis");
      return nullptr;
    }
    std::vector<double> anchors;
    if (anchors_obj != Py_None) {
      Buffer view(anchors_obj, static_cast<Py_ssize_t>(3 * fids.size()), true);
      if (!view.ok) {
        PyErr_SetString(PyExc_ValueError, "anchors must be a float64 (n_frames, 3) C-contiguous array or None");
        return nullptr;
      }
      anchors.assign(view.data(), view.data() + 3 * fids.size());
    }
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
    auto *node = new RowsNode(model_obj, m, fids, axes, anchors.empty() ? nullptr : anchors.data(), kp, kd, B, dt);
    PyObject *capsule = PyCapsule_New(node, kRowsCapsule, destroy_rows);
    if (capsule == nullptr) delete node;
    return capsule;
  } catch (const bp::error_already_set &) {
    return nullptr;
  } catch (const std::exception &e) {
    PyErr_SetString(PyExc_RuntimeError, e.what());
    return nullptr;
  }
}

// rows_step(node, x, u, out) -> bool
PyObject *rows_step(PyObject *, PyObject *const *args, Py_ssize_t nargs) {
  if (nargs != 4) {
    PyErr_SetString(PyExc_TypeError, "rows_step(node, x, u, out)");
    return nullptr;
  }
  RowsNode *n = rows_node_of(args[0]);
  if (n == nullptr) return nullptr;
  try {
    Buffer out(args[3], n->model->nq + n->model->nv, true);
    if (!out.ok) {
      PyErr_SetString(PyExc_ValueError, "out must be a writable float64 array of nx numbers");
      return nullptr;
    }
    if (!rows_forward(*n, args[1], args[2])) Py_RETURN_FALSE;
    rows_write_next(*n, out.data());
  } catch (const std::exception &e) {
    PyErr_SetString(PyExc_RuntimeError, e.what());
    return nullptr;
  }
  Py_RETURN_TRUE;
}

// rows_jacobians(node, x, u, f_x, f_u) -> bool
PyObject *rows_jacobians(PyObject *, PyObject *const *args, Py_ssize_t nargs) {
  if (nargs != 5) {
    PyErr_SetString(PyExc_TypeError, "rows_jacobians(node, x, u, f_x, f_u)");
    return nullptr;
  }
  RowsNode *n = rows_node_of(args[0]);
  if (n == nullptr) return nullptr;
  const auto nv = n->model->nv;
  try {
    Buffer fx(args[3], 4 * nv * nv, true), fu(args[4], 2 * nv * n->B.cols(), true);
    if (!fx.ok || !fu.ok) {
      PyErr_SetString(PyExc_ValueError, "f_x, f_u must be writable float64 (ndx, ndx) and (ndx, nu) arrays");
      return nullptr;
    }
    if (!rows_forward(*n, args[1], args[2])) Py_RETURN_FALSE;
    rows_write_jacobians(*n, fx.data(), fu.data());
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
    {"make_rows", make_rows, METH_VARARGS, "make_rows(model, frame_ids, axes, anchors, Kp, Kd, B, dt) -> node"},
    {"rows_step", reinterpret_cast<PyCFunction>(reinterpret_cast<void (*)()>(rows_step)), METH_FASTCALL,
     "rows_step(node, x, u, out) -> bool"},
    {"rows_jacobians", reinterpret_cast<PyCFunction>(reinterpret_cast<void (*)()>(rows_jacobians)), METH_FASTCALL,
     "rows_jacobians(node, x, u, f_x, f_u) -> bool"},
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

// One node of rh_ddp.legged.ContactDynamics (the path through Pinocchio's constraint dynamics) in one compiled call.
//
// x = [q; v], u -> x' = [integrate(q, dt w); v + dt a],  a = constraintDynamics(q, v, tau = B u), with w = v + dt a
// (semi-implicit Euler, the default) or w = v (explicit Euler, the paper's), and the Jacobians in tangent
// coordinates (write_euler_jacobians below), exactly what the Python methods compute, from the same Pinocchio routines: the per-call Python overhead
// (argument checks, splits, copies, the wrappers' conversions) is what this saves.
// The planar contacts (rh_ddp.legged._PointContactRows with fixed rows) have their own node below (RowsNode,
// make_rows and the rows_ entry points): the same x', f_x, f_u with v' and its derivatives from that class's KKT
// system on the kept world rows instead of constraintDynamics. A RowsNode without actuation also solves the impact
// reset's rigid impact and its "keep" projection on its rows, with their Jacobians (RowsNode::impact, make_impact and
// rows_impact: rh_ddp.legged.impact._ImpulseProjector's numbers).
//
// The pinocchio::Model is the Python object's own and the rigid constraint models are copied from the Python ones
// (both found through the boost::python converters that Pinocchio's bindings registered), so this module links the
// libboost_python and libpinocchio_default that the pin wheel ships and is only valid beside the Pinocchio it was
// compiled against: rh_ddp/compiled.py checks PINOCCHIO_VERSION (below) against pin.__version__ before using it.
// The algorithms themselves are the library's (csrc/definitions_in_libpinocchio says why and how).
//
// Beside one node's step and Jacobians, each node kind evaluates the Jacobians along a whole segment of the horizon
// and rolls trajectories through it in closed loop in one call (jacobians_along, closed_loop: the entry points
// near the end), so that an iteration of DDP crosses into Python once per segment, not once per node.
//
// Arrays cross as buffers (float64, C-contiguous, checked here); a call returns False when an input is not such
// an array of the right length or holds NaN/Inf, and the caller then takes the Python path, which raises its error.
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
#include <algorithm>
#include <array>
#include <exception>
#include <memory>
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
  bool semi_implicit;  // the Euler step's configuration update: q' = integrate(q, dt v') (true) or dt v (false)
  Eigen::VectorXd q, v, tau, dq;  // workspaces of the exact types libpinocchio_default instantiates
  Eigen::MatrixXd D0, D1;
  // the derivatives' outputs, column-major: the overload that libpinocchio_default exports (the one writing into
  // data.ddq_dq & co., row-major, is only inline in the headers, and we do not compile the algorithm ourselves)
  Eigen::MatrixXd a_q, a_v, a_tau, l_q, l_v, l_tau;
  pinocchio::ProximalSettings settings;  // the defaults, as the Python bindings use them

  Node(PyObject *obj, const pinocchio::Model &m, const ConstraintModels &cms, const RowMatrix &b, double step,
       bool semi)
      : model_object(obj), model(&m), constraints(cms), data(m), B(b), dt(step), semi_implicit(semi), q(m.nq), v(m.nv), tau(m.nv),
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
  static constexpr const char *kCapsule = "rh_ddp._contact_node.Node";
  Eigen::Index nx() const { return model->nq + model->nv; }
  Eigen::Index ndx() const { return 2 * model->nv; }
  Eigen::Index nu() const { return B.cols(); }
  void forward(const double *x, const double *u);
  void write_next(double *out);
  void write_jacobians(double *fx_out, double *fu_out);
  // the contact forces of the last forward(), as the constraint models hold them (data.lambda_c)
  Eigen::Index nforces() const {
    Eigen::Index n = 0;
    for (const auto &cm : constraints) n += cm.type == pinocchio::CONTACT_3D ? 3 : 6;
    return n;
  }
  const Eigen::VectorXd &forces() const { return data.lambda_c; }
};

// The Euler step on the manifold (both node kinds): v' = v + dt a and
//   explicit (the paper's):            q' = integrate(q, dt v),
//   semi-implicit (Crocoddyl's, the default for multibody stages):  q' = integrate(q, dt v'),
// so that under the semi-implicit step a torque cannot change the velocity without the configuration following.
void write_euler_step(const pinocchio::Model &model, const Eigen::VectorXd &q, const Eigen::VectorXd &v,
                      const Eigen::VectorXd &a, double dt, bool semi_implicit, Eigen::VectorXd &dq, double *out) {
  const auto nq = model.nq, nv = model.nv;
  Eigen::Map<Eigen::VectorXd> v_next(out + nq, nv);
  v_next = v + dt * a;
  if (semi_implicit)
    dq = dt * v_next;
  else
    dq = dt * v;
  Eigen::Map<Eigen::VectorXd> q_next(out, nq);
  pinocchio::integrate(model, q, dq, q_next);
}

// Its Jacobians in tangent coordinates, from v' 's derivatives (both node kinds), with
// V_x = [dt a_q, I + dt a_v], V_u = dt a_tau B the rows of v':
//   explicit:       f_x = [[D0, dt D1], V_x],            f_u = [0; V_u],       D0, D1 = dIntegrate(q, dt v)
//   semi-implicit:  f_x = [[D0, 0] + dt D1 V_x; V_x],    f_u = [dt D1 V_u; V_u], D0, D1 = dIntegrate(q, dt v').
void write_euler_jacobians(const pinocchio::Model &model, const Eigen::VectorXd &q, const Eigen::VectorXd &v,
                           const Eigen::VectorXd &a, double dt, bool semi_implicit, const Eigen::MatrixXd &a_q,
                           const Eigen::MatrixXd &a_v, const Eigen::MatrixXd &a_tau, const RowMatrix &B,
                           Eigen::VectorXd &dq, Eigen::MatrixXd &D0, Eigen::MatrixXd &D1, double *fx_out,
                           double *fu_out) {
  const auto nv = model.nv;
  if (semi_implicit)
    dq = dt * (v + dt * a);
  else
    dq = dt * v;
  pinocchio::dIntegrate(model, q, dq, D0, pinocchio::ARG0);
  pinocchio::dIntegrate(model, q, dq, D1, pinocchio::ARG1);
  Eigen::Map<RowMatrix> fx(fx_out, 2 * nv, 2 * nv), fu(fu_out, 2 * nv, B.cols());
  fx.bottomLeftCorner(nv, nv) = dt * a_q;
  fx.bottomRightCorner(nv, nv) = dt * a_v;
  fx.bottomRightCorner(nv, nv).diagonal().array() += 1.0;
  fu.bottomRows(nv).noalias() = dt * (a_tau * B);
  if (semi_implicit) {
    fx.topLeftCorner(nv, nv) = D0;
    fx.topLeftCorner(nv, nv).noalias() += dt * (D1 * fx.bottomLeftCorner(nv, nv));
    fx.topRightCorner(nv, nv).noalias() = dt * (D1 * fx.bottomRightCorner(nv, nv));
    fu.topRows(nv).noalias() = dt * (D1 * fu.bottomRows(nv));
  } else {
    fx.topLeftCorner(nv, nv) = D0;
    fx.topRightCorner(nv, nv) = dt * D1;
    fu.topRows(nv).setZero();
  }
}

template <class N>
void destroy(PyObject *capsule) {
  delete static_cast<N *>(PyCapsule_GetPointer(capsule, N::kCapsule));
}

// A float64 C-contiguous buffer of exactly n numbers (an output: writable, any shape; an input: 1-D), else ok is
// false with no Python error set.
// (A stack of inputs, `stacked`: any shape too.)
struct Buffer {
  Py_buffer view{};
  bool ok = false;
  Buffer(PyObject *obj, Py_ssize_t n, bool writable, bool stacked = false) {
    int flags = PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | (writable ? PyBUF_WRITABLE : 0);
    if (PyObject_GetBuffer(obj, &view, flags) != 0) {
      PyErr_Clear();
      return;
    }
    ok = view.itemsize == 8 && view.format != nullptr && view.format[0] == 'd' && view.format[1] == '\0' &&
         view.len == n * 8 && (writable || stacked || view.ndim == 1);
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

// The node's three computations, on inputs the entry points below have checked (finite, the right lengths).
// forward: tau = B u and a = constraintDynamics(q, v, tau).
void Node::forward(const double *x, const double *u) {
  const auto nq = model->nq, nv = model->nv;
  q = Eigen::Map<const Eigen::VectorXd>(x, nq);
  v = Eigen::Map<const Eigen::VectorXd>(x + nq, nv);
  tau.noalias() = B * Eigen::Map<const Eigen::VectorXd>(u, B.cols());
  pinocchio::constraintDynamics(*model, data, q, v, tau, constraints, datas);
}

void Node::write_next(double *out) { write_euler_step(*model, q, v, data.ddq, dt, semi_implicit, dq, out); }

void Node::write_jacobians(double *fx_out, double *fu_out) {
  const auto nc = data.lambda_c.size();  // set by constraintDynamics in forward(); resize is free once sized
  l_q.resize(nc, model->nv);
  l_v.resize(nc, model->nv);
  l_tau.resize(nc, model->nv);
  pinocchio::computeConstraintDynamicsDerivatives(*model, data, constraints, datas, settings, a_q, a_v, a_tau, l_q,
                                                  l_v, l_tau);
  write_euler_jacobians(*model, q, v, data.ddq, dt, semi_implicit, a_q, a_v, a_tau, B, dq, D0, D1, fx_out, fu_out);
}

// The pinocchio.Model behind a Python object (Pinocchio's Boost.Python converter), or nullptr with a TypeError.
const pinocchio::Model *model_from(PyObject *obj) {
  void *ptr = bp::converter::get_lvalue_from_python(obj, bp::converter::registered<pinocchio::Model>::converters);
  if (ptr == nullptr) {
    PyErr_Clear();
    PyErr_SetString(PyExc_TypeError, "expected a pinocchio.Model");
  }
  return static_cast<const pinocchio::Model *>(ptr);
}

// The actuation matrix B, a float64 (nv, nu) C-contiguous array, into B; false with a Python error otherwise.
bool read_actuation(PyObject *b_obj, Eigen::Index nv, RowMatrix &B) {
  Py_buffer view;
  if (PyObject_GetBuffer(b_obj, &view, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | PyBUF_ND) != 0) return false;
  const bool shaped = view.ndim == 2 && view.shape[0] == nv && view.format[0] == 'd' && view.format[1] == '\0';
  if (shaped) B = Eigen::Map<const RowMatrix>(static_cast<double *>(view.buf), view.shape[0], view.shape[1]);
  PyBuffer_Release(&view);
  if (!shaped) PyErr_SetString(PyExc_ValueError, "B must be a float64 (nv, nu) C-contiguous array");
  return shaped;
}

// make(model, constraint_models, B, dt, semi_implicit=False) -> capsule
PyObject *make(PyObject *, PyObject *args) {
  PyObject *model_obj, *cms_obj, *b_obj;
  double dt;
  int semi = 0;
  if (!PyArg_ParseTuple(args, "OOOd|p", &model_obj, &cms_obj, &b_obj, &dt, &semi)) return nullptr;
  try {
    const pinocchio::Model *model = model_from(model_obj);
    if (model == nullptr) return nullptr;
    void *cms_ptr = bp::converter::get_lvalue_from_python(
        cms_obj, bp::converter::registered<ConstraintModels>::converters);
    if (cms_ptr == nullptr) {
      PyErr_Clear();
      PyErr_SetString(PyExc_TypeError, "make() needs a StdVec_RigidConstraintModel");
      return nullptr;
    }
    const pinocchio::Model &m = *model;
    const ConstraintModels &constraint_models = *static_cast<const ConstraintModels *>(cms_ptr);
    RowMatrix B;
    if (!read_actuation(b_obj, m.nv, B)) return nullptr;
    Node *node = new Node(model_obj, m, constraint_models, B, dt, semi != 0);
    PyObject *capsule = PyCapsule_New(node, Node::kCapsule, destroy<Node>);
    if (capsule == nullptr) delete node;
    return capsule;
  } catch (const bp::error_already_set &) {
    return nullptr;
  } catch (const std::exception &e) {
    PyErr_SetString(PyExc_RuntimeError, e.what());
    return nullptr;
  }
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
  bool semi_implicit;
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
  // impact(): the velocity coordinates it holds (the "keep" projection's K), its KKT system and workspaces
  std::vector<Eigen::Index> kept;
  // the model without gravity (and its Data): RNEA's q-derivative there at (q, 0, a) is d(M(q) a)/dq alone
  std::unique_ptr<pinocchio::Model> weightless;
  std::unique_ptr<pinocchio::Data> weightless_data;
  pinocchio::container::aligned_vector<pinocchio::Force> no_forces;
  Eigen::MatrixXd kkt_impact, rhs_impact, sol_impact, rhs_impact_q;
  Eigen::VectorXd mu;
  Eigen::PartialPivLU<Eigen::MatrixXd> lu_impact;

  RowsNode(PyObject *obj, const pinocchio::Model &m, const std::vector<pinocchio::FrameIndex> &fids,
           const std::vector<int> &kept, const double *anchor_points, double kp, double kd, const RowMatrix &b,
           double step, bool semi)
      : model_object(obj), model(&m), data(m), frames(fids), axes(kept), anchored(anchor_points != nullptr),
        Kp(kp), Kd(kd), dt(step), semi_implicit(semi), B(b), nc(static_cast<Eigen::Index>(fids.size() * kept.size())), q(m.nq), v(m.nv),
        tau(m.nv), dq(m.nv), gamma(nc), a(m.nv), lam(nc), J(nc, m.nv),
        D0(Eigen::MatrixXd::Zero(m.nv, m.nv)), D1(Eigen::MatrixXd::Zero(m.nv, m.nv)), kkt(m.nv + nc, m.nv + nc),
        rhs(m.nv + nc, 3 * m.nv), term(m.nv, m.nv), a_q(m.nv, m.nv), a_v(m.nv, m.nv), a_tau(m.nv, m.nv),
        J6(6, m.nv), v_dq(6, m.nv), a_dq(6, m.nv), a_dv(6, m.nv), a_da(6, m.nv), dF(3, m.nv), c_dq(3, m.nv),
        c_dv(3, m.nv), vel_dq(3, m.nv), acc_dq(3, m.nv), acc_dv(3, m.nv), r2_q(m.nv), sol(m.nv + nc, 3 * m.nv),
        rhs_forward(m.nv + nc), sol_forward(m.nv + nc),
        fext(m.njoints, pinocchio::Force::Zero()), local_forces(fids.size(), Eigen::Vector3d::Zero()),
        no_forces(m.njoints, pinocchio::Force::Zero()) {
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
  static constexpr const char *kCapsule = "rh_ddp._contact_node.RowsNode";
  Eigen::Index nx() const { return model->nq + model->nv; }
  Eigen::Index ndx() const { return 2 * model->nv; }
  Eigen::Index nu() const { return B.cols(); }
  Eigen::Index nforces() const { return nc; }
  const Eigen::VectorXd &forces() const { return lam; }  // the kept world rows' forces of the last forward()
  void forward(const double *x, const double *u);
  void write_next(double *out);
  void write_jacobians(double *fx_out, double *fu_out);
  void hold(const std::vector<Eigen::Index> &coordinates);
  void impact(const double *q_in, const double *w_in, double *v_out, double *v_w_out, double *v_q_out);

 private:
  void set_external_forces(const Eigen::VectorXd &rows);
  pinocchio::Motion point_velocity_dq(std::size_t i, Eigen::Matrix3d &rotation);
  void add_rotation_term();
};

// _PointContactRows.forward: a, lam (and J) at (q, v, tau = B u).
void RowsNode::forward(const double *x, const double *u) {
  RowsNode &n = *this;
  const pinocchio::Model &model = *n.model;
  const auto nq = model.nq, nv = model.nv;
  n.q = Eigen::Map<const Eigen::VectorXd>(x, nq);
  n.v = Eigen::Map<const Eigen::VectorXd>(x + nq, nv);
  n.tau.noalias() = n.B * Eigen::Map<const Eigen::VectorXd>(u, n.B.cols());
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
}

void RowsNode::write_next(double *out) { write_euler_step(*model, q, v, a, dt, semi_implicit, dq, out); }

// _PointContactRows.forward_derivatives after forward(), then the node's f_x, f_u as Node's.
void RowsNode::write_jacobians(double *fx_out, double *fu_out) {
  RowsNode &n = *this;
  const pinocchio::Model &model = *n.model;
  pinocchio::Data &data = n.data;
  const Eigen::Index nv = model.nv, nc = n.nc;
  n.set_external_forces(n.lam);
  pinocchio::computeRNEADerivatives(model, data, n.q, n.v, n.a, n.fext);  // data.dtau_dq, dtau_dv, M (upper)
  data.M.triangularView<Eigen::StrictlyLower>() = data.M.transpose().triangularView<Eigen::StrictlyLower>();
  n.term.setZero();
  n.add_rotation_term();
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
    Eigen::Matrix3d rotation;
    const pinocchio::Motion twist = n.point_velocity_dq(i, rotation);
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
  write_euler_jacobians(model, n.q, n.v, n.a, n.dt, n.semi_implicit, n.a_q, n.a_v, n.a_tau, n.B, n.dq, n.D0, n.D1,
                        fx_out, fu_out);
}

// Frame i's kinematic derivatives in LOCAL (v_dq, a_dq, a_dv, a_da, from data's last RNEA derivatives) and its
// point's world-velocity derivative in q from them, vel_dq = R (d(nu)/dq - [nu]x J_w) (d(R y)/dq = R (dy/dq -
// [y]x J_w)); rotation gets the frame's R, and the frame's LOCAL twist is returned. Shared by write_jacobians()
// and impact().
pinocchio::Motion RowsNode::point_velocity_dq(std::size_t i, Eigen::Matrix3d &rotation) {
  const pinocchio::Model &m = *model;
  const auto f = frames[i];
  rotation = pinocchio::updateFramePlacement(m, data, f).rotation();
  v_dq.setZero();
  a_dq.setZero();
  a_dv.setZero();
  a_da.setZero();
  pinocchio::getFrameAccelerationDerivatives(m, data, f, pinocchio::LOCAL, v_dq, a_dq, a_dv, a_da);
  const pinocchio::Motion twist = pinocchio::getFrameVelocity(m, data, f, pinocchio::LOCAL);
  dF = v_dq.topRows<3>();
  dF.noalias() -= pinocchio::skew(twist.linear()) * a_da.bottomRows<3>();  // a_da's angular rows: J_w
  vel_dq.noalias() = rotation * dF;
  return twist;
}

// The world forces on the kept rows as external forces on the parent joints, in their frames at the placements in
// data (_PointContactRows._external_forces).
void RowsNode::set_external_forces(const Eigen::VectorXd &rows) {
  for (const auto joint : parents) fext[joint].setZero();
  for (std::size_t i = 0; i < frames.size(); ++i) {
    Eigen::Vector3d world = Eigen::Vector3d::Zero();
    for (std::size_t k = 0; k < axes.size(); ++k) world[axes[k]] = rows[row(i, k)];
    const auto joint = parents[i];
    const Eigen::Vector3d F = data.oMi[joint].rotation().transpose() * world;
    local_forces[i] = F;
    fext[joint] = fext[joint] + pinocchio::Force(F, point_skews[i] * F);
  }
}

// term += the term that holds each force of the last set_external_forces fixed in world axes while its joint
// rotates, J_j^T [[F]x J_w; [r]x [F]x J_w], from the joint Jacobians in data (_PointContactRows._rotation_term).
void RowsNode::add_rotation_term() {
  const pinocchio::Model &m = *model;
  for (std::size_t i = 0; i < frames.size(); ++i) {
    J6.setZero();
    pinocchio::getJointJacobian(m, data, parents[i], pinocchio::LOCAL, J6);
    dF.noalias() = pinocchio::skew(local_forces[i]) * J6.bottomRows<3>();
    term.noalias() += J6.topRows<3>().transpose() * dF;
    c_dq.noalias() = point_skews[i] * dF;
    term.noalias() += J6.bottomRows<3>().transpose() * c_dq;
  }
}

// The velocity coordinates impact() holds at their value in w (the "keep" projection's K), and its workspaces.
void RowsNode::hold(const std::vector<Eigen::Index> &coordinates) {
  kept = coordinates;
  const Eigen::Index nv = model->nv, size = nv + nc + static_cast<Eigen::Index>(kept.size());
  kkt_impact.setZero(size, size);
  rhs_impact.setZero(size, 1 + nv);
  sol_impact.setZero(size, 1 + nv);
  rhs_impact_q.setZero(size, nv);
  mu.setZero(static_cast<Eigen::Index>(kept.size()));
  weightless.reset(new pinocchio::Model(*model));
  weightless->gravity.setZero();
  weightless_data.reset(new pinocchio::Data(*weightless));
}

// rh_ddp.legged.impact._ImpulseProjector on these rows: the velocity v nearest to w in the kinetic-energy metric
// with J v = 0 and K v = K w (K the held coordinates; none: the rigid impact v = Pi w), from one LU of
//   [[M, -J^T, -K^T], [J, 0, 0], [K, 0, 0]] [v; lambda; mu] = [M w; 0; K w]
// (J and M from computeAllTerms at (q, 0); the Python path takes them from computeJointJacobians and crba, the same
// numbers to rounding), with dv/dw from the same factors (right-hand sides [M; 0; K]) and, when v_q_out is not null,
// dv/dq at fixed w by the implicit-function theorem on the residuals S1 = M(q) (v - w) - J^T lambda - K^T mu (the
// forces held in world axes), S2 = J(q) v, S3 = K (v - w) (K is constant): dS1/dq from RNEA's derivatives at
// (q, 0, v - w) on the model without gravity, with the impulses as external forces, dS2/dq from the kinematic
// derivatives that RNEA's derivatives at (q, v, 0) leave (only the algorithms the stance nodes instantiate: the
// module's size and build stay theirs). An exactly singular KKT system gives NaN, as the Python path's LAPACK
// solves do.
void RowsNode::impact(const double *q_in, const double *w_in, double *v_out, double *v_w_out, double *v_q_out) {
  RowsNode &n = *this;
  const pinocchio::Model &model = *n.model;
  pinocchio::Data &data = n.data;
  const Eigen::Index nv = model.nv, nc = n.nc, nk = static_cast<Eigen::Index>(n.kept.size());
  n.q = Eigen::Map<const Eigen::VectorXd>(q_in, model.nq);
  n.v = Eigen::Map<const Eigen::VectorXd>(w_in, nv);  // w
  Eigen::Map<Eigen::VectorXd> v_plus(v_out, nv);
  n.dq.setZero();
  pinocchio::computeAllTerms(model, data, n.q, n.dq);  // placements, joint Jacobians, M (upper)
  for (std::size_t i = 0; i < n.frames.size(); ++i) {
    n.J6.setZero();
    pinocchio::getFrameJacobian(model, data, n.frames[i], pinocchio::LOCAL_WORLD_ALIGNED, n.J6);
    for (std::size_t k = 0; k < n.axes.size(); ++k) n.J.row(n.row(i, k)) = n.J6.row(n.axes[k]);
  }
  data.M.triangularView<Eigen::StrictlyLower>() = data.M.transpose().triangularView<Eigen::StrictlyLower>();
  n.kkt_impact.topLeftCorner(nv, nv) = data.M;
  n.kkt_impact.block(0, nv, nv, nc) = -n.J.transpose();
  n.kkt_impact.block(nv, 0, nc, nv) = n.J;
  for (Eigen::Index j = 0; j < nk; ++j) {
    n.kkt_impact(n.kept[j], nv + nc + j) = -1.0;
    n.kkt_impact(nv + nc + j, n.kept[j]) = 1.0;
  }
  n.lu_impact.compute(n.kkt_impact);
  if ((n.lu_impact.matrixLU().diagonal().array() == 0.0).any()) {
    v_plus.setConstant(std::nan(""));
    if (v_w_out != nullptr) Eigen::Map<RowMatrix>(v_w_out, nv, nv).setConstant(std::nan(""));
    if (v_q_out != nullptr) Eigen::Map<RowMatrix>(v_q_out, nv, nv).setConstant(std::nan(""));
    return;
  }
  n.rhs_impact.block(0, 0, nv, 1).noalias() = data.M * n.v;
  for (Eigen::Index j = 0; j < nk; ++j) n.rhs_impact(nv + nc + j, 0) = n.v[n.kept[j]];
  if (v_w_out != nullptr) {  // dv/dw: the right-hand sides [M; 0; K]
    n.rhs_impact.block(0, 1, nv, nv) = data.M;
    for (Eigen::Index j = 0; j < nk; ++j) n.rhs_impact(nv + nc + j, 1 + n.kept[j]) = 1.0;
    n.sol_impact = n.lu_impact.solve(n.rhs_impact);
    Eigen::Map<RowMatrix>(v_w_out, nv, nv) = n.sol_impact.block(0, 1, nv, nv);
  } else {
    n.sol_impact.col(0) = n.lu_impact.solve(n.rhs_impact.col(0));
  }
  v_plus = n.sol_impact.block(0, 0, nv, 1);
  if (v_q_out == nullptr) return;
  n.lam = n.sol_impact.block(nv, 0, nc, 1);  // the impulses on the rows
  n.set_external_forces(n.lam);  // (in the parent joints' frames at q's placements in data)
  n.a = v_plus - n.v;
  pinocchio::computeRNEADerivatives(*n.weightless, *n.weightless_data, n.q, n.dq, n.a, n.fext);
  n.term.setZero();
  n.add_rotation_term();  // (from data's joint Jacobians at q)
  n.rhs_impact_q.topRows(nv) = n.term - n.weightless_data->dtau_dq;  // -dS1/dq
  // -dS2/dq: the rows of d(J(q) v)/dq at fixed v, the points' world velocity derivatives from LOCAL ones, from the
  // kinematic derivatives at (q, v, 0)
  n.a = v_plus;
  pinocchio::computeRNEADerivatives(model, data, n.q, n.a, n.dq, n.no_forces);
  for (std::size_t i = 0; i < n.frames.size(); ++i) {
    Eigen::Matrix3d rotation;
    n.point_velocity_dq(i, rotation);
    for (std::size_t k = 0; k < n.axes.size(); ++k) n.rhs_impact_q.row(nv + n.row(i, k)) = -n.vel_dq.row(n.axes[k]);
  }
  // (the rows of S3 stay zero)
  Eigen::Map<RowMatrix>(v_q_out, nv, nv) = n.lu_impact.solve(n.rhs_impact_q).topRows(nv);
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

// The frame ids (each a frame of m) and the kept world axes (increasing among 0, 1, 2) of a rows node, at least one
// of each; false with a Python error set otherwise.
bool read_rows(const pinocchio::Model &m, PyObject *fids_obj, PyObject *axes_obj,
               std::vector<pinocchio::FrameIndex> &fids, std::vector<int> &axes) {
  std::vector<long> fids_in, axes_in;
  if (!read_ints(fids_obj, fids_in) || !read_ints(axes_obj, axes_in)) return false;
  for (long f : fids_in) {
    if (f < 0 || f >= static_cast<long>(m.nframes)) {
      PyErr_SetString(PyExc_ValueError, "frame id out of range");
      return false;
    }
    fids.push_back(static_cast<pinocchio::FrameIndex>(f));
  }
  for (long a : axes_in) {
    if (a < 0 || a > 2 || (!axes.empty() && a <= axes.back())) {
      PyErr_SetString(PyExc_ValueError, "axes must be increasing among 0, 1, 2");
      return false;
    }
    axes.push_back(static_cast<int>(a));
  }
  if (fids.empty() || axes.empty()) {
    PyErr_SetString(PyExc_ValueError, "a rows node needs at least one frame and one axis");
    return false;
  }
  return true;
}

// make_rows(model, frame_ids, axes, anchors (n_frames, 3) or None, Kp, Kd, B, dt, semi_implicit=False) -> capsule
PyObject *make_rows(PyObject *, PyObject *args) {
  PyObject *model_obj, *fids_obj, *axes_obj, *anchors_obj, *b_obj;
  double kp, kd, dt;
  int semi = 0;
  if (!PyArg_ParseTuple(args, "OOOOddOd|p", &model_obj, &fids_obj, &axes_obj, &anchors_obj, &kp, &kd, &b_obj, &dt,
                        &semi))
    return nullptr;
  try {
    const pinocchio::Model *model = model_from(model_obj);
    if (model == nullptr) return nullptr;
    const pinocchio::Model &m = *model;
    std::vector<pinocchio::FrameIndex> fids;
    std::vector<int> axes;
    if (!read_rows(m, fids_obj, axes_obj, fids, axes)) return nullptr;
    std::vector<double> anchors;
    if (anchors_obj != Py_None) {
      Buffer view(anchors_obj, static_cast<Py_ssize_t>(3 * fids.size()), true);
      if (!view.ok) {
        PyErr_SetString(PyExc_ValueError, "anchors must be a float64 (n_frames, 3) C-contiguous array or None");
        return nullptr;
      }
      anchors.assign(view.data(), view.data() + 3 * fids.size());
    }
    RowMatrix B;
    if (!read_actuation(b_obj, m.nv, B)) return nullptr;
    auto *node = new RowsNode(model_obj, m, fids, axes, anchors.empty() ? nullptr : anchors.data(), kp, kd, B, dt,
                              semi != 0);
    PyObject *capsule = PyCapsule_New(node, RowsNode::kCapsule, destroy<RowsNode>);
    if (capsule == nullptr) delete node;
    return capsule;
  } catch (const bp::error_already_set &) {
    return nullptr;
  } catch (const std::exception &e) {
    PyErr_SetString(PyExc_RuntimeError, e.what());
    return nullptr;
  }
}

// ---- the Python entry points, one template for both node kinds ----------------------------------------------
//
// step(node, x, u, out) -> bool                         out = x'
// jacobians(node, x, u, f_x, f_u) -> bool               f_x (ndx, ndx), f_u (ndx, nu)
// jacobians_along(node, T, xs, us, f_x, f_u) -> bool    every row of xs (T, nx), us (T, nu): f_x (T, ndx, ndx), f_u
//                                                       (T, ndx, nu), in one call (rh_ddp.problem.DynamicsModel)
// closed_loop(node, X, U, b, n, lo, hi, xs, us, Ks, kappas, step, lower, upper) -> bool
//     rolls b trajectories through the stage nodes lo..hi-1 of this mode, in place, under the policy
//     u_k = us[k] + Ks[k] (x_k [-] xs[k]) + step kappas[k], clipped to [lower[k], upper[k]], x_{k+1} = f(x_k, u_k):
//     X (b, n+1, nx) holds each x_lo on entry and gets x_{lo+1..hi}, U (b, n, nu) gets u_lo..u_{hi-1};
//     xs (n+1, nx), us (n, nu), Ks (n, nu, ndx), kappas and the bounds (n, nu) or None. [-] is
//     pinocchio::difference on q. A row whose state or control is not finite goes on as NaN (what
//     rh_ddp.rollout.simulate does: the line search rejects it), as does one the dynamics turn NaN.
// A False return means an input was not finite float64 C-contiguous of the right size: the caller takes the Python
// path, which converts the input or raises its error. An output of the wrong size is a ValueError.

template <class N>
N *node_from(PyObject *capsule) {
  return static_cast<N *>(PyCapsule_GetPointer(capsule, N::kCapsule));
}

// An input of n finite numbers (stacked: any shape, else 1-D).
struct Input : Buffer {
  Input(PyObject *obj, Py_ssize_t n, bool stacked = false) : Buffer(obj, n, false, stacked) {
    ok = ok && all_finite(data(), n);
  }
};

// An optional input (None: absent, ok; otherwise float64 C-contiguous of n numbers, not checked for finiteness:
// a NaN there makes the controls NaN, which the rollout handles).
struct Optional {
  std::unique_ptr<Buffer> buffer;
  bool ok = true;
  Optional(PyObject *obj, Py_ssize_t n) {
    if (obj == Py_None) return;
    buffer = std::make_unique<Buffer>(obj, n, false, true);
    ok = buffer->ok;
  }
  const double *data() const { return buffer ? buffer->data() : nullptr; }
};

PyObject *wrong_output(const char *what) {
  PyErr_SetString(PyExc_ValueError, what);
  return nullptr;
}

template <class F>
PyObject *guarded(F &&body) {
  try {
    return body();
  } catch (const bp::error_already_set &) {
    return nullptr;
  } catch (const std::exception &e) {
    PyErr_SetString(PyExc_RuntimeError, e.what());
    return nullptr;
  }
}

template <class N>
PyObject *step(PyObject *, PyObject *const *args, Py_ssize_t nargs) {
  if (nargs != 4) return wrong_output("step(node, x, u, out)");
  N *n = node_from<N>(args[0]);
  if (n == nullptr) return nullptr;
  return guarded([&]() -> PyObject * {
    Buffer out(args[3], n->nx(), true);
    if (!out.ok) return wrong_output("out must be a writable float64 array of nx numbers");
    Input x(args[1], n->nx()), u(args[2], n->nu());
    if (!x.ok || !u.ok) Py_RETURN_FALSE;
    n->forward(x.data(), u.data());
    n->write_next(out.data());
    Py_RETURN_TRUE;
  });
}

template <class N>
PyObject *jacobians(PyObject *, PyObject *const *args, Py_ssize_t nargs) {
  if (nargs != 5) return wrong_output("jacobians(node, x, u, f_x, f_u)");
  N *n = node_from<N>(args[0]);
  if (n == nullptr) return nullptr;
  return guarded([&]() -> PyObject * {
    Buffer fx(args[3], n->ndx() * n->ndx(), true), fu(args[4], n->ndx() * n->nu(), true);
    if (!fx.ok || !fu.ok) return wrong_output("f_x, f_u must be writable float64 (ndx, ndx) and (ndx, nu) arrays");
    Input x(args[1], n->nx()), u(args[2], n->nu());
    if (!x.ok || !u.ok) Py_RETURN_FALSE;
    n->forward(x.data(), u.data());
    n->write_jacobians(fx.data(), fu.data());
    Py_RETURN_TRUE;
  });
}

// forces_along(node, T, xs, us, out): the contact forces (T, nforces) at every row of xs (T, nx), us (T, nu), as
// the node's forward() leaves them (Node: data.lambda_c in the constraint models' frames; RowsNode: the kept world
// rows); a row whose inputs are not finite is NaN. False (nothing written) where the arrays are not float64
// C-contiguous of the right sizes.
template <class N>
PyObject *forces_along(PyObject *, PyObject *const *args, Py_ssize_t nargs) {
  if (nargs != 5) return wrong_output("forces_along(node, T, xs, us, out)");
  N *n = node_from<N>(args[0]);
  if (n == nullptr) return nullptr;
  const Py_ssize_t T = PyLong_AsSsize_t(args[1]);
  if (PyErr_Occurred()) return nullptr;
  if (T < 0) return wrong_output("forces_along needs T >= 0");
  return guarded([&]() -> PyObject * {
    const Eigen::Index nf = n->nforces();
    Buffer out(args[4], T * nf, true);
    if (!out.ok) return wrong_output("out must be a writable float64 array of T rows of nforces numbers");
    Buffer xs(args[2], T * n->nx(), false, true), us(args[3], T * n->nu(), false, true);
    if (!xs.ok || !us.ok) Py_RETURN_FALSE;
    for (Py_ssize_t k = 0; k < T; ++k) {
      const double *x = xs.data() + k * n->nx(), *u = us.data() + k * n->nu();
      double *row = out.data() + k * nf;
      if (!all_finite(x, n->nx()) || !all_finite(u, n->nu())) {
        std::fill(row, row + nf, std::nan(""));
        continue;
      }
      n->forward(x, u);
      Eigen::Map<Eigen::VectorXd>(row, nf) = n->forces().head(nf);
    }
    Py_RETURN_TRUE;
  });
}

template <class N>
PyObject *jacobians_along(PyObject *, PyObject *const *args, Py_ssize_t nargs) {
  if (nargs != 6) return wrong_output("jacobians_along(node, T, xs, us, f_x, f_u)");
  N *n = node_from<N>(args[0]);
  if (n == nullptr) return nullptr;
  const Py_ssize_t T = PyLong_AsSsize_t(args[1]);
  if (PyErr_Occurred()) return nullptr;
  if (T < 0) return wrong_output("jacobians_along needs T >= 0");
  return guarded([&]() -> PyObject * {
    const Eigen::Index nx = n->nx(), ndx = n->ndx(), nu = n->nu();
    Buffer fx(args[4], T * ndx * ndx, true), fu(args[5], T * ndx * nu, true);
    if (!fx.ok || !fu.ok) return wrong_output("f_x, f_u must be writable float64 (T, ndx, ndx), (T, ndx, nu) arrays");
    Input xs(args[2], T * nx, true), us(args[3], T * nu, true);
    if (!xs.ok || !us.ok) Py_RETURN_FALSE;
    for (Py_ssize_t k = 0; k < T; ++k) {
      n->forward(xs.data() + k * nx, us.data() + k * nu);
      n->write_jacobians(fx.data() + k * ndx * ndx, fu.data() + k * ndx * nu);
    }
    Py_RETURN_TRUE;
  });
}

template <class N>
PyObject *closed_loop(PyObject *, PyObject *const *args, Py_ssize_t nargs) {
  if (nargs != 14)
    return wrong_output("closed_loop(node, X, U, b, n, lo, hi, xs, us, Ks, kappas, step, lower, upper)");
  N *n = node_from<N>(args[0]);
  if (n == nullptr) return nullptr;
  const Py_ssize_t b = PyLong_AsSsize_t(args[3]), horizon = PyLong_AsSsize_t(args[4]);
  const Py_ssize_t lo = PyLong_AsSsize_t(args[5]), hi = PyLong_AsSsize_t(args[6]);
  const double eps = PyFloat_AsDouble(args[11]);
  if (PyErr_Occurred()) return nullptr;
  if (b < 0 || horizon < 0 || lo < 0 || hi < lo || hi > horizon)
    return wrong_output("closed_loop needs b, n >= 0 and 0 <= lo <= hi <= n");
  return guarded([&]() -> PyObject * {
    const pinocchio::Model &model = *n->model;
    const Eigen::Index nq = model.nq, nv = model.nv, nx = n->nx(), ndx = n->ndx(), nu = n->nu();
    Buffer X(args[1], b * (horizon + 1) * nx, true), U(args[2], b * horizon * nu, true);
    if (!X.ok || !U.ok) return wrong_output("X, U must be writable float64 (b, n+1, nx) and (b, n, nu) arrays");
    Buffer xs(args[7], (horizon + 1) * nx, false, true), us(args[8], horizon * nu, false, true),
        Ks(args[9], horizon * nu * ndx, false, true);
    Optional kappas(args[10], horizon * nu), lower(args[12], horizon * nu), upper(args[13], horizon * nu);
    if (!xs.ok || !us.ok || !Ks.ok || !kappas.ok || !lower.ok || !upper.ok) Py_RETURN_FALSE;
    const bool feedforward = kappas.data() != nullptr && eps != 0.0;
    Eigen::VectorXd dx(ndx), u(nu), dq(nv);
    const double nan = std::nan("");
    for (Py_ssize_t r = 0; r < b; ++r) {
      double *Xr = X.data() + r * (horizon + 1) * nx;
      double *Ur = U.data() + r * horizon * nu;
      for (Py_ssize_t k = lo; k < hi; ++k) {
        const double *x = Xr + k * nx, *ref = xs.data() + k * nx;
        double *x_next = Xr + (k + 1) * nx, *u_out = Ur + k * nu;
        if (!all_finite(x, nx)) {
          std::fill(u_out, u_out + nu, nan);
          std::fill(x_next, x_next + nx, nan);
          continue;
        }
        pinocchio::difference(model, Eigen::Map<const Eigen::VectorXd>(ref, nq),
                              Eigen::Map<const Eigen::VectorXd>(x, nq), dq);
        dx.head(nv) = dq;
        dx.tail(nv) = Eigen::Map<const Eigen::VectorXd>(x + nq, nv) - Eigen::Map<const Eigen::VectorXd>(ref + nq, nv);
        u.noalias() = Eigen::Map<const RowMatrix>(Ks.data() + k * nu * ndx, nu, ndx) * dx;
        u += Eigen::Map<const Eigen::VectorXd>(us.data() + k * nu, nu);
        if (feedforward) u += eps * Eigen::Map<const Eigen::VectorXd>(kappas.data() + k * nu, nu);
        for (Eigen::Index i = 0; i < nu; ++i) {  // np.clip: NaN stays NaN
          if (lower.data() != nullptr && u[i] < lower.data()[k * nu + i]) u[i] = lower.data()[k * nu + i];
          if (upper.data() != nullptr && u[i] > upper.data()[k * nu + i]) u[i] = upper.data()[k * nu + i];
        }
        std::copy(u.data(), u.data() + nu, u_out);
        if (!all_finite(u.data(), nu)) {
          std::fill(x_next, x_next + nx, nan);
          continue;
        }
        n->forward(x, u.data());
        n->write_next(x_next);
      }
    }
    Py_RETURN_TRUE;
  });
}

// frame_translations(model, frame_id, X, N, out) -> bool: the world position of one frame at the configurations
// q_i = X[i, :nq] of N states X (N, nx), into out (N, 3); a row of X that is not finite gives NaN (rh_ddp.legged
// .frame_heights, which the fall rules evaluate over whole grids of rollouts). forwardKinematics and one
// updateFramePlacement a row, Pinocchio's own; False if X is not float64 C-contiguous (the caller loops in Python).
PyObject *frame_translations(PyObject *, PyObject *const *args, Py_ssize_t nargs) {
  if (nargs != 5) return wrong_output("frame_translations(model, frame_id, X, N, out)");
  const pinocchio::Model *model_ptr = model_from(args[0]);
  if (model_ptr == nullptr) return nullptr;
  const pinocchio::Model &model = *model_ptr;
  const long frame = PyLong_AsLong(args[1]);
  const Py_ssize_t N = PyLong_AsSsize_t(args[3]);
  if (PyErr_Occurred()) return nullptr;
  if (frame < 0 || frame >= static_cast<long>(model.nframes) || N < 0)
    return wrong_output("frame_translations needs a frame id of the model and N >= 0");
  return guarded([&]() -> PyObject * {
    const Eigen::Index nq = model.nq, nx = model.nq + model.nv;
    Buffer out(args[4], 3 * N, true);
    if (!out.ok) return wrong_output("out must be a writable float64 (N, 3) array");
    Buffer X(args[2], N * nx, false, true);
    if (!X.ok) Py_RETURN_FALSE;
    pinocchio::Data data(model);
    Eigen::VectorXd q(nq);
    const auto fid = static_cast<pinocchio::FrameIndex>(frame);
    for (Py_ssize_t i = 0; i < N; ++i) {
      const double *x = X.data() + i * nx;
      double *p = out.data() + 3 * i;
      if (!all_finite(x, nx)) {
        std::fill(p, p + 3, std::nan(""));
        continue;
      }
      q = Eigen::Map<const Eigen::VectorXd>(x, nq);
      pinocchio::forwardKinematics(model, data, q);
      const Eigen::Vector3d t = pinocchio::updateFramePlacement(model, data, fid).translation();
      std::copy(t.data(), t.data() + 3, p);
    }
    Py_RETURN_TRUE;
  });
}

// ---- the multibody state x = [q; v] over stacks of states (rh_ddp.legged.MultibodyState) ----------------------
//
// state_difference(model, X0, X1, N, out) -> bool     out_i = X1_i [-] X0_i = [difference(q0, q1); v1 - v0] (N, ndx)
// state_integrate(model, X, DX, N, out) -> bool       out_i = X_i [+] DX_i = [integrate(q, dq); v + dv]   (N, nx)
// quadratic_state_derivatives(model, W, x_ref, X, T, l_x, l_xx) -> bool
//     the gradient and the Gauss-Newton Hessian of r' W r (rh_ddp.costs' own), r = X_t [-] x_ref, at each of T states:
//     l_x = 2 J' W r, l_xx = 2 J' W J, J = dr/dx = [[dDifference(q_ref, q, ARG1), 0], [0, I]] (the quadratic costs
//     of rh_ddp.costs on a floating base; W (ndx, ndx) symmetric).
// Pinocchio's own difference, integrate and dDifference, row by row without Python between them; False when an
// array is not float64 C-contiguous of the right size (the caller loops in Python).

Py_ssize_t count_from(PyObject *obj) {
  const Py_ssize_t n = PyLong_AsSsize_t(obj);
  if (n < 0 && !PyErr_Occurred()) PyErr_SetString(PyExc_ValueError, "a count must be >= 0");
  return n;
}

// The shape both row-wise state maps share: (model, A, B, N, out) with rows of widths a, b -> out of width o,
// widths from (nq, nv); op(model, row of A, row of B, row of out).
template <class Widths, class RowOp>
PyObject *state_rows(PyObject *const *args, Py_ssize_t nargs, const char *signature, Widths widths, RowOp op) {
  if (nargs != 5) return wrong_output(signature);
  const pinocchio::Model *model = model_from(args[0]);
  const Py_ssize_t N = model == nullptr ? -1 : count_from(args[3]);
  if (PyErr_Occurred()) return nullptr;
  return guarded([&]() -> PyObject * {
    const auto [a, b, o] = widths(model->nq, model->nv);
    Buffer out(args[4], N * o, true);
    if (!out.ok) return wrong_output("out must be a writable float64 array of N rows of the output's width");
    Buffer A(args[1], N * a, false, true), B(args[2], N * b, false, true);
    if (!A.ok || !B.ok) Py_RETURN_FALSE;
    for (Py_ssize_t i = 0; i < N; ++i) op(*model, A.data() + i * a, B.data() + i * b, out.data() + i * o);
    Py_RETURN_TRUE;
  });
}

using ConstVector = Eigen::Map<const Eigen::VectorXd>;

PyObject *state_difference(PyObject *, PyObject *const *args, Py_ssize_t nargs) {
  Eigen::VectorXd dq;
  return state_rows(
      args, nargs, "state_difference(model, X0, X1, N, out)",
      [](Eigen::Index nq, Eigen::Index nv) { return std::array<Eigen::Index, 3>{nq + nv, nq + nv, 2 * nv}; },
      [&dq](const pinocchio::Model &model, const double *x0, const double *x1, double *out) {
        const auto nq = model.nq, nv = model.nv;
        dq.resize(nv);
        pinocchio::difference(model, ConstVector(x0, nq), ConstVector(x1, nq), dq);
        Eigen::Map<Eigen::VectorXd>(out, nv) = dq;
        Eigen::Map<Eigen::VectorXd>(out + nv, nv) = ConstVector(x1 + nq, nv) - ConstVector(x0 + nq, nv);
      });
}

PyObject *state_integrate(PyObject *, PyObject *const *args, Py_ssize_t nargs) {
  Eigen::VectorXd q;
  return state_rows(
      args, nargs, "state_integrate(model, X, DX, N, out)",
      [](Eigen::Index nq, Eigen::Index nv) { return std::array<Eigen::Index, 3>{nq + nv, 2 * nv, nq + nv}; },
      [&q](const pinocchio::Model &model, const double *x, const double *dx, double *out) {
        const auto nq = model.nq, nv = model.nv;
        q.resize(nq);
        pinocchio::integrate(model, ConstVector(x, nq), ConstVector(dx, nv), q);
        Eigen::Map<Eigen::VectorXd>(out, nq) = q;
        Eigen::Map<Eigen::VectorXd>(out + nq, nv) = ConstVector(x + nq, nv) + ConstVector(dx + nv, nv);
      });
}

PyObject *quadratic_state_derivatives(PyObject *, PyObject *const *args, Py_ssize_t nargs) {
  if (nargs != 7) return wrong_output("quadratic_state_derivatives(model, W, x_ref, X, T, l_x, l_xx)");
  const pinocchio::Model *model = model_from(args[0]);
  const Py_ssize_t T = model == nullptr ? -1 : count_from(args[4]);
  if (PyErr_Occurred()) return nullptr;
  return guarded([&]() -> PyObject * {
    const Eigen::Index nq = model->nq, nv = model->nv, nx = nq + nv, ndx = 2 * nv;
    Buffer l_x(args[5], T * ndx, true), l_xx(args[6], T * ndx * ndx, true);
    if (!l_x.ok || !l_xx.ok) return wrong_output("l_x, l_xx must be writable float64 (T, ndx), (T, ndx, ndx) arrays");
    Buffer W(args[1], ndx * ndx, false, true), ref(args[2], nx, false, true), X(args[3], T * nx, false, true);
    if (!W.ok || !ref.ok || !X.ok) Py_RETURN_FALSE;
    // J = [[D1, 0], [0, I]] is block diagonal: J' W J = [[D1' Wqq D1, D1' Wqv], [Wvq D1, Wvv]] and
    // J' W r = [D1' (W r)_q; (W r)_v], an eighth of the dense products' work
    const Eigen::Map<const RowMatrix> Wm(W.data(), ndx, ndx);
    const Eigen::Map<const Eigen::VectorXd> q_ref(ref.data(), nq), v_ref(ref.data() + nq, nv);
    Eigen::VectorXd r(ndx), Wr(ndx), dq(nv);
    Eigen::MatrixXd D1 = Eigen::MatrixXd::Zero(nv, nv), WqqD1(nv, nv), WvqD1(nv, nv);
    for (Py_ssize_t t = 0; t < T; ++t) {
      const double *x = X.data() + t * nx;
      const Eigen::Map<const Eigen::VectorXd> q(x, nq), v(x + nq, nv);
      pinocchio::difference(*model, q_ref, q, dq);
      r.head(nv) = dq;
      r.tail(nv) = v - v_ref;
      pinocchio::dDifference(*model, q_ref, q, D1, pinocchio::ARG1);
      Wr.noalias() = Wm * r;
      Eigen::Map<Eigen::VectorXd> gx(l_x.data() + t * ndx, ndx);
      gx.head(nv).noalias() = 2.0 * (D1.transpose() * Wr.head(nv));
      gx.tail(nv) = 2.0 * Wr.tail(nv);
      WqqD1.noalias() = Wm.topLeftCorner(nv, nv) * D1;
      WvqD1.noalias() = Wm.bottomLeftCorner(nv, nv) * D1;
      Eigen::Map<RowMatrix> H(l_xx.data() + t * ndx * ndx, ndx, ndx);
      H.topLeftCorner(nv, nv).noalias() = 2.0 * (D1.transpose() * WqqD1);
      H.bottomLeftCorner(nv, nv) = 2.0 * WvqD1;
      H.topRightCorner(nv, nv) = H.bottomLeftCorner(nv, nv).transpose();  // W symmetric: D1' Wqv = (Wvq D1)'
      H.bottomRightCorner(nv, nv) = 2.0 * Wm.bottomRightCorner(nv, nv);
    }
    Py_RETURN_TRUE;
  });
}

// make_impact(model, frame_ids, axes, kept) -> node: a rows node for RowsNode::impact (no actuation, no Baumgarte
// terms, no step) holding the velocity coordinates ``kept`` (increasing, each in [0, nv); empty: the rigid impact).
PyObject *make_impact(PyObject *, PyObject *args) {
  PyObject *model_obj, *fids_obj, *axes_obj, *kept_obj;
  if (!PyArg_ParseTuple(args, "OOOO", &model_obj, &fids_obj, &axes_obj, &kept_obj)) return nullptr;
  return guarded([&]() -> PyObject * {
    const pinocchio::Model *model = model_from(model_obj);
    if (model == nullptr) return nullptr;
    const pinocchio::Model &m = *model;
    std::vector<pinocchio::FrameIndex> fids;
    std::vector<int> axes;
    if (!read_rows(m, fids_obj, axes_obj, fids, axes)) return nullptr;
    std::vector<long> kept_in;
    if (!read_ints(kept_obj, kept_in)) return nullptr;
    std::vector<Eigen::Index> kept;
    for (long c : kept_in) {
      if (c < 0 || c >= m.nv || (!kept.empty() && c <= kept.back())) {
        PyErr_SetString(PyExc_ValueError, "kept coordinates must be increasing in [0, nv)");
        return nullptr;
      }
      kept.push_back(static_cast<Eigen::Index>(c));
    }
    auto *node = new RowsNode(model_obj, m, fids, axes, nullptr, 0.0, 0.0, RowMatrix(m.nv, 0), 0.0, false);
    node->hold(kept);
    PyObject *capsule = PyCapsule_New(node, RowsNode::kCapsule, destroy<RowsNode>);
    if (capsule == nullptr) delete node;
    return capsule;
  });
}

// rows_impact(node, q, w, v, v_w or None, v_q or None) -> bool: RowsNode::impact at q from w: v (nv,) and, unless
// None, v_w = dv/dw (nv, nv) and v_q = dv/dq (nv, nv). False (nothing written) where q or w is not a finite float64
// array of the right length.
PyObject *rows_impact(PyObject *, PyObject *const *args, Py_ssize_t nargs) {
  if (nargs != 6) return wrong_output("rows_impact(node, q, w, v, v_w, v_q)");
  RowsNode *n = node_from<RowsNode>(args[0]);
  if (n == nullptr) return nullptr;
  return guarded([&]() -> PyObject * {
    const Eigen::Index nq = n->model->nq, nv = n->model->nv;
    Buffer v(args[3], nv, true);
    if (!v.ok) return wrong_output("v must be a writable float64 array of nv numbers");
    std::unique_ptr<Buffer> v_w, v_q;
    if (args[4] != Py_None) {
      v_w.reset(new Buffer(args[4], nv * nv, true));
      if (!v_w->ok) return wrong_output("v_w must be a writable float64 (nv, nv) array or None");
    }
    if (args[5] != Py_None) {
      v_q.reset(new Buffer(args[5], nv * nv, true));
      if (!v_q->ok) return wrong_output("v_q must be a writable float64 (nv, nv) array or None");
    }
    Input q(args[1], nq), w(args[2], nv);
    if (!q.ok || !w.ok) Py_RETURN_FALSE;
    n->impact(q.data(), w.data(), v.data(), v_w ? v_w->data() : nullptr, v_q ? v_q->data() : nullptr);
    Py_RETURN_TRUE;
  });
}

PyCFunction fast(PyObject *(*f)(PyObject *, PyObject *const *, Py_ssize_t)) {
  return reinterpret_cast<PyCFunction>(reinterpret_cast<void (*)()>(f));
}

PyMethodDef methods[] = {
    {"make", make, METH_VARARGS, "make(model, constraint_models, B, dt, semi_implicit=False) -> node"},
    {"step", fast(step<Node>), METH_FASTCALL,
     "step(node, x, u, out) -> bool: out = x' (False: x or u not finite float64 arrays of the right length)"},
    {"jacobians", fast(jacobians<Node>), METH_FASTCALL, "jacobians(node, x, u, f_x, f_u) -> bool"},
    {"jacobians_along", fast(jacobians_along<Node>), METH_FASTCALL,
     "jacobians_along(node, T, xs, us, f_x, f_u) -> bool"},
    {"closed_loop", fast(closed_loop<Node>), METH_FASTCALL,
     "closed_loop(node, X, U, b, n, lo, hi, xs, us, Ks, kappas, step, lower, upper) -> bool"},
    {"make_rows", make_rows, METH_VARARGS, "make_rows(model, frame_ids, axes, anchors, Kp, Kd, B, dt, semi_implicit=False) -> node"},
    {"forces_along", fast(forces_along<Node>), METH_FASTCALL, "forces_along(node, T, xs, us, out) -> bool"},
    {"rows_forces_along", fast(forces_along<RowsNode>), METH_FASTCALL,
     "rows_forces_along(node, T, xs, us, out) -> bool"},
    {"rows_step", fast(step<RowsNode>), METH_FASTCALL, "rows_step(node, x, u, out) -> bool"},
    {"rows_jacobians", fast(jacobians<RowsNode>), METH_FASTCALL,
     "rows_jacobians(node, x, u, f_x, f_u) -> bool"},
    {"rows_jacobians_along", fast(jacobians_along<RowsNode>), METH_FASTCALL,
     "rows_jacobians_along(node, T, xs, us, f_x, f_u) -> bool"},
    {"rows_closed_loop", fast(closed_loop<RowsNode>), METH_FASTCALL,
     "rows_closed_loop(node, X, U, b, n, lo, hi, xs, us, Ks, kappas, step, lower, upper) -> bool"},
    {"make_impact", make_impact, METH_VARARGS, "make_impact(model, frame_ids, axes, kept) -> node"},
    {"rows_impact", fast(rows_impact), METH_FASTCALL, "rows_impact(node, q, w, v, v_w, v_q) -> bool"},
    {"frame_translations", fast(frame_translations), METH_FASTCALL,
     "frame_translations(model, frame_id, X, N, out) -> bool"},
    {"state_difference", fast(state_difference), METH_FASTCALL, "state_difference(model, X0, X1, N, out) -> bool"},
    {"state_integrate", fast(state_integrate), METH_FASTCALL, "state_integrate(model, X, DX, N, out) -> bool"},
    {"quadratic_state_derivatives", fast(quadratic_state_derivatives), METH_FASTCALL,
     "quadratic_state_derivatives(model, W, x_ref, X, T, l_x, l_xx) -> bool"},
    {nullptr, nullptr, 0, nullptr}};

PyModuleDef module = {PyModuleDef_HEAD_INIT, "_contact_node", "One ContactDynamics node in one compiled call.", -1,
                      methods};

}  // namespace

PyMODINIT_FUNC PyInit__contact_node() {
  PyObject *m = PyModule_Create(&module);
  if (m == nullptr) return nullptr;
  if (PyModule_AddStringConstant(m, "PINOCCHIO_VERSION", PINOCCHIO_VERSION) != 0 ||
      PyModule_AddStringConstant(m, "BOOST_VERSION", BOOST_LIB_VERSION) != 0 ||
      // the Euler steps make() and make_rows() take (their semi_implicit flag)
      PyModule_AddStringConstant(m, "INTEGRATORS", "euler semi_implicit") != 0) {
    Py_DECREF(m);
    return nullptr;
  }
  return m;
}

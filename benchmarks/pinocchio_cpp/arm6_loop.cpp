// The C++ Pinocchio yardstick of benchmarks/arm6_speed.py: the closed loop of a fixed-base arm
// under PD+ with the feedforward (9) of the nominal model, integrated by fixed-step RK4.
//
//   u   = M_n(q) qdd_d + C_n(q, qd) qd_d + g_n(q) + Kp (q_d - q) + Kd (qd_d - qd)   (nominal model)
//   qdd = aba(q, qd, u) = M^-1 (u - C qd - g)                                       (actual model)
//
// M_n by crba, C_n by computeCoriolisMatrix (the Christoffel C), g_n by computeGeneralizedGravity,
// the plant by aba. Both models are the URDF with a point mass (the payload) added to the inertia
// of the body that carries the payload frame. The reference is a table, row i holding
// [q_d, qd_d, qdd_d] at t = i h / 2, so the loop spends its time in Pinocchio, as the Python
// loop and the compiled gainbench loop (which also tabulates its reference) do.
//
// Every algorithm is called with Eigen::Ref<const VectorXd> arguments: that matches the explicit
// instantiations the pin wheel's libpinocchio_default ships (extern template), so the translation
// unit does not instantiate the algorithms itself (about 20 s to compile instead of 2 minutes).
// Built by arm6_speed.py as a shared library; the C functions below are its whole interface.
#include <pinocchio/parsers/urdf.hpp>
#include <pinocchio/algorithm/aba.hpp>
#include <pinocchio/algorithm/crba.hpp>
#include <pinocchio/algorithm/rnea.hpp>

#include <cstring>
#include <exception>
#include <memory>
#include <stdexcept>
#include <string>

namespace pin = pinocchio;
using Eigen::VectorXd;
using CRef = Eigen::Ref<const VectorXd>;

namespace {

struct Arm {
  pin::Model nominal, actual;
  std::unique_ptr<pin::Data> dn, da;
};

void fail(char* err, int size, const std::string& text) {
  if (err != nullptr && size > 0) {
    std::strncpy(err, text.c_str(), static_cast<size_t>(size) - 1);
    err[size - 1] = '\0';
  }
}

// The URDF model with ``mass`` kg at ``offset`` (in the frame ``frame``) added to the body that
// carries that frame, and the given gravity vector.
pin::Model build(const char* urdf, const char* frame, const double* offset, double mass, const double* gravity) {
  pin::Model model;
  pin::urdf::buildModel(std::string(urdf), model);
  if (model.nq != model.nv) throw std::runtime_error("the model has joints with nq != nv (continuous joints)");
  if (!model.existFrame(frame)) throw std::runtime_error(std::string("no frame named ") + frame);
  const pin::Frame& f = model.frames[model.getFrameId(frame)];
  const Eigen::Vector3d p(offset[0], offset[1], offset[2]);
  model.inertias[f.parentJoint] += pin::Inertia(mass, f.placement.act(p), Eigen::Matrix3d::Zero());
  model.gravity.linear(Eigen::Vector3d(gravity[0], gravity[1], gravity[2]));
  return model;
}

}  // namespace

extern "C" {

// A handle on the nominal and actual models, or null with the reason in err.
void* arm6_open(const char* urdf, const char* frame, const double* offset, double nominal_mass, double actual_mass,
                const double* gravity, char* err, int err_size) {
  try {
    auto arm = std::make_unique<Arm>();
    arm->nominal = build(urdf, frame, offset, nominal_mass, gravity);
    arm->actual = build(urdf, frame, offset, actual_mass, gravity);
    arm->dn = std::make_unique<pin::Data>(arm->nominal);
    arm->da = std::make_unique<pin::Data>(arm->actual);
    return arm.release();
  } catch (const std::exception& exc) {
    fail(err, err_size, exc.what());
  }
  return nullptr;
}

int arm6_nv(void* handle) { return static_cast<Arm*>(handle)->nominal.nv; }

void arm6_close(void* handle) { delete static_cast<Arm*>(handle); }

// ``steps`` RK4 steps of length h from x0 = [q0, v0]; table holds 2 steps + 1 rows of 3 nv numbers.
// Writes the final [q, v] to x_out. Returns 0, or 1 with the reason in err.
int arm6_run(void* handle, const double* x0, const double* kp, const double* kd, const double* table, double h,
             int steps, double* x_out, char* err, int err_size) {
  try {
    Arm& arm = *static_cast<Arm*>(handle);
    pin::Data& dn = *arm.dn;
    pin::Data& da = *arm.da;
    const int n = arm.nominal.nv;
    const Eigen::Map<const VectorXd> Kp(kp, n), Kd(kd, n);
    VectorXd q = Eigen::Map<const VectorXd>(x0, n), v = Eigen::Map<const VectorXd>(x0 + n, n);
    VectorXd u(n), qt(n), vt(n), a1(n), a2(n), a3(n), a4(n), v2(n), v3(n), v4(n);
    auto accel = [&](const VectorXd& qq, const VectorXd& vv, int row, VectorXd& out) {
      const double* r = table + static_cast<long>(row) * 3 * n;
      const Eigen::Map<const VectorXd> qd(r, n), vd(r + n, n), ad(r + 2 * n, n);
      pin::crba(arm.nominal, dn, CRef(qq), pin::Convention::LOCAL);
      dn.M.triangularView<Eigen::StrictlyLower>() = dn.M.transpose().triangularView<Eigen::StrictlyLower>();
      pin::computeCoriolisMatrix(arm.nominal, dn, CRef(qq), CRef(vv));
      pin::computeGeneralizedGravity(arm.nominal, dn, CRef(qq));
      u.noalias() = dn.M * ad;
      u.noalias() += dn.C * vd;
      u += dn.g + Kp.cwiseProduct(qd - qq) + Kd.cwiseProduct(vd - vv);
      out = pin::aba(arm.actual, da, CRef(qq), CRef(vv), CRef(u), pin::Convention::LOCAL);
    };
    for (int k = 0; k < steps; ++k) {
      accel(q, v, 2 * k, a1);
      qt = q + 0.5 * h * v; v2 = v + 0.5 * h * a1; accel(qt, v2, 2 * k + 1, a2);
      qt = q + 0.5 * h * v2; v3 = v + 0.5 * h * a2; accel(qt, v3, 2 * k + 1, a3);
      qt = q + h * v3; v4 = v + h * a3; accel(qt, v4, 2 * k + 2, a4);
      q += h / 6 * (v + 2 * v2 + 2 * v3 + v4);
      v += h / 6 * (a1 + 2 * a2 + 2 * a3 + a4);
    }
    Eigen::Map<VectorXd>(x_out, n) = q;
    Eigen::Map<VectorXd>(x_out + n, n) = v;
    return 0;
  } catch (const std::exception& exc) {
    fail(err, err_size, exc.what());
  }
  return 1;
}

}  // extern "C"

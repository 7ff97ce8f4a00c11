//! The design plant and the mixed-sensitivity augmentation: G(s) = vehicle(δ → q) ·
//! servo · Padé(delay), the inner loop of the cascade (docs/model.md §9–§10), and the
//! generalised plant P with z = [W1 e; W2 u; W3 G u], v = e = w − G u.

use crate::hinf::GeneralizedPlant;
use crate::lti::{Lti, pade};
use crate::weights::Weights;
use model::actuator::ActuatorConfig;
use model::linearize::LinearModel;
use nalgebra::{DMatrix, DVector, RowDVector};

/// The cavitator → pitch-rate plant with servo and Padé delay (minimal vehicle part).
pub fn design_plant(linear: &LinearModel, act: &ActuatorConfig, delay_s: f64, pade_order: usize) -> Lti {
    // The vehicle's δc → q channel; states invisible at q (θ, u) are dropped.
    let a = DMatrix::from_column_slice(4, 4, linear.a.as_slice());
    let b = DVector::from_column_slice(linear.b.column(0).as_slice());
    let c = RowDVector::from_row_slice(&[0.0, 0.0, 1.0, 0.0]);
    let (am, bm, cm) = model::analysis::minimal::minimal(&a, &b, &c);
    let n = am.nrows();
    let vehicle = Lti {
        a: am,
        b: DMatrix::from_column_slice(n, 1, bm.as_slice()),
        c: DMatrix::from_row_slice(1, n, cm.as_slice()),
        d: DMatrix::zeros(1, 1),
    };
    // ω²/(s² + 2ζωs + ω²) on states [δ, δ̇].
    let (w, z) = (act.omega_rad_s, act.zeta);
    let servo = Lti {
        a: DMatrix::from_row_slice(2, 2, &[0.0, 1.0, -w * w, -2.0 * z * w]),
        b: DMatrix::from_row_slice(2, 1, &[0.0, w * w]),
        c: DMatrix::from_row_slice(1, 2, &[1.0, 0.0]),
        d: DMatrix::zeros(1, 1),
    };
    pade(delay_s, pade_order).then(&servo).then(&vehicle)
}

/// The generalised plant of the mixed-sensitivity problem (as python-control's `augw`):
/// inputs [w, u], outputs [z1?, z2?, z3?, v] for the weights given.
pub fn augment(g: &Lti, w: &Weights) -> GeneralizedPlant {
    let w1 = w.w1.map(|x| x.lti());
    let w2 = w.w2.map(|x| x.lti());
    let w3 = w.w3.map(|x| x.lti());
    let ng = g.order();
    let sizes = [w1.as_ref(), w2.as_ref(), w3.as_ref()].map(|x| x.map_or(0, Lti::order));
    let n = ng + sizes.iter().sum::<usize>();
    let nz = [w1.is_some(), w2.is_some(), w3.is_some()].iter().filter(|x| **x).count();
    let (mut a, mut b, mut c, mut d) =
        (DMatrix::zeros(n, n), DMatrix::zeros(n, 2), DMatrix::zeros(nz + 1, n), DMatrix::zeros(nz + 1, 2));
    // G: xg' = Ag xg + Bg u, y = Cg xg (strictly proper).
    a.view_mut((0, 0), (ng, ng)).copy_from(&g.a);
    b.view_mut((0, 1), (ng, 1)).copy_from(&g.b);
    let cg = &g.c;
    let (mut row, mut at) = (0, ng);
    // W1 on e = w − y.
    if let Some(w1) = &w1 {
        let k = w1.order();
        a.view_mut((at, at), (k, k)).copy_from(&w1.a);
        a.view_mut((at, 0), (k, ng)).copy_from(&(-(&w1.b * cg)));
        b.view_mut((at, 0), (k, 1)).copy_from(&w1.b);
        c.view_mut((row, at), (1, k)).copy_from(&w1.c);
        c.view_mut((row, 0), (1, ng)).copy_from(&(-(&w1.d * cg)));
        d[(row, 0)] = w1.d[(0, 0)];
        row += 1;
        at += k;
    }
    // W2 on u.
    if let Some(w2) = &w2 {
        let k = w2.order();
        a.view_mut((at, at), (k, k)).copy_from(&w2.a);
        b.view_mut((at, 1), (k, 1)).copy_from(&w2.b);
        c.view_mut((row, at), (1, k)).copy_from(&w2.c);
        d[(row, 1)] = w2.d[(0, 0)];
        row += 1;
        at += k;
    }
    // W3 on y.
    if let Some(w3) = &w3 {
        let k = w3.order();
        a.view_mut((at, at), (k, k)).copy_from(&w3.a);
        a.view_mut((at, 0), (k, ng)).copy_from(&(&w3.b * cg));
        c.view_mut((row, at), (1, k)).copy_from(&w3.c);
        c.view_mut((row, 0), (1, ng)).copy_from(&(&w3.d * cg));
        row += 1;
    }
    // v = w − y.
    c.view_mut((row, 0), (1, ng)).copy_from(&(-cg));
    d[(row, 0)] = 1.0;
    GeneralizedPlant { sys: Lti { a, b, c, d }.balanced(), controls: 1, measurements: 1 }
}

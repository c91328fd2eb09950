// laws_probe.wgsl: evaluates one law of laws.wgsl per case, for the law-by-law parity test
// (tests/gpu_parity.rs). Case layout: 40 f32 inputs, [0] = function id; 16 f32 outputs.

@group(0) @binding(0) var<storage, read_write> inp: array<f32>;
@group(0) @binding(1) var<storage, read_write> outp: array<f32>;

fn x(a: u32, k: u32) -> f32 {
    return inp[a + 1u + k];
}

fn kin_at(a: u32, k: u32) -> PairKinematics {
    return pair_kinematics(x(a, k), x(a, k + 1u), x(a, k + 2u), x(a, k + 3u), x(a, k + 4u), x(a, k + 5u), x(a, k + 6u), x(a, k + 7u));
}

fn put(o: u32, k: u32, v: f32) {
    outp[o + k] = v;
}

fn put_res(o: u32, k: u32, r: PairResultant) {
    put(o, k, r.fx_on_j);
    put(o, k + 1u, r.fy_on_j);
    put(o, k + 2u, r.m_on_i);
    put(o, k + 3u, r.m_on_j);
}

fn geom_at(a: u32, k: u32) -> ParallelBondGeometry {
    return ParallelBondGeometry(x(a, k), x(a, k + 1u), x(a, k + 2u), x(a, k + 3u), x(a, k + 4u), x(a, k + 5u));
}

@compute @workgroup_size(64)
fn probe(@builtin(global_invocation_id) gid: vec3<u32>) {
    let c = gid.x;
    if (c + 1u) * 40u > arrayLength(&inp) {
        return;
    }
    let a = c * 40u;
    let o = c * 16u;
    let f = u32(inp[a]);
    switch f {
        case 0u: {
            let k = kin_at(a, 0u);
            put(o, 0u, k.nx); put(o, 1u, k.ny); put(o, 2u, k.dist_m); put(o, 3u, k.overlap_m);
            put(o, 4u, k.vn_m_s); put(o, 5u, k.vs_m_s); put(o, 6u, k.wrel_rad_s); put(o, 7u, k.arm_i_m); put(o, 8u, k.arm_j_m);
        }
        case 1u: {
            put_res(o, 0u, pair_resultant(kin_at(a, 0u), x(a, 8u), x(a, 9u), x(a, 10u)));
        }
        case 2u: {
            put(o, 0u, series_stiffness(x(a, 0u), x(a, 1u)));
        }
        case 3u: {
            put(o, 0u, linear_normal_force(x(a, 0u), x(a, 1u), x(a, 2u) > 0.5));
        }
        case 4u: {
            let r = shear_force_coulomb(x(a, 0u), x(a, 1u), x(a, 2u), x(a, 3u), x(a, 4u), x(a, 5u) > 0.5);
            put(o, 0u, r.fs); put(o, 1u, select(0.0, 1.0, r.slipped));
        }
        case 5u: {
            put(o, 0u, f32(contact_bond_check(x(a, 0u), x(a, 1u), x(a, 2u), x(a, 3u))));
        }
        case 6u: {
            let r = after_contact_bond_break(u32(x(a, 0u)), x(a, 1u), x(a, 2u), x(a, 3u));
            put(o, 0u, r.x); put(o, 1u, r.y);
        }
        case 7u: {
            let g = parallel_bond_geometry(x(a, 0u), x(a, 1u), x(a, 2u), x(a, 3u), x(a, 4u));
            put(o, 0u, g.radius_m); put(o, 1u, g.area_m2); put(o, 2u, g.inertia_m4);
            put(o, 3u, g.kn_area_n_m); put(o, 4u, g.ks_area_n_m); put(o, 5u, g.kn_inertia_nm_rad);
        }
        case 8u: {
            let r = parallel_bond_increment(geom_at(a, 0u), x(a, 6u), x(a, 7u), x(a, 8u), x(a, 9u), x(a, 10u), x(a, 11u), x(a, 12u));
            put(o, 0u, r.x); put(o, 1u, r.y); put(o, 2u, r.z);
        }
        case 9u: {
            let r = parallel_bond_stresses(geom_at(a, 0u), x(a, 6u), x(a, 7u), x(a, 8u));
            put(o, 0u, r.x); put(o, 1u, r.y);
        }
        case 10u: {
            put(o, 0u, f32(parallel_bond_check(x(a, 0u), x(a, 1u), x(a, 2u), x(a, 3u))));
        }
        case 11u: {
            put(o, 0u, local_damping(x(a, 0u), x(a, 1u), x(a, 2u)));
        }
        case 12u: {
            let r = wall_contact_step(x(a, 0u), x(a, 1u), x(a, 2u), x(a, 3u), x(a, 4u), x(a, 5u), x(a, 6u), x(a, 7u), x(a, 8u), x(a, 9u), x(a, 10u), x(a, 11u));
            put(o, 0u, r.fs); put(o, 1u, r.fx); put(o, 2u, r.fy); put(o, 3u, r.m);
        }
        case 13u: {
            // fs, mr, kn, ks, mu, mu_r, r_bar; kin 8; dt
            let r = unbonded_contact_step(x(a, 0u), x(a, 1u), x(a, 2u), x(a, 3u), x(a, 4u), x(a, 5u), x(a, 6u), kin_at(a, 7u), x(a, 15u));
            put(o, 0u, r.fs); put_res(o, 1u, r.r); put(o, 5u, r.mr);
        }
        case 14u: {
            put(o, 0u, strength_force(x(a, 0u), x(a, 1u), x(a, 2u)));
        }
        case 15u: {
            // flags cb, pb; cs_fs, cs_mr, pb_fn, pb_fs, pb_m; law (kn ks mu cbn cbs, geom 6, pbn pbs,
            // rolling_mu kr r_bar); kin 8; u; dt
            let law = BondLaw(x(a, 7u), x(a, 8u), x(a, 9u), x(a, 10u), x(a, 11u), geom_at(a, 12u), x(a, 18u), x(a, 19u),
                x(a, 20u), x(a, 21u), x(a, 22u));
            let r = bonded_pair_step(x(a, 0u) > 0.5, x(a, 1u) > 0.5, x(a, 2u), x(a, 3u), x(a, 4u), x(a, 5u), x(a, 6u), law, kin_at(a, 23u), x(a, 31u), x(a, 32u));
            put(o, 0u, select(0.0, 1.0, r.cb_intact)); put(o, 1u, select(0.0, 1.0, r.pb_intact));
            put(o, 2u, r.cs_fs); put(o, 3u, r.pb_fn); put(o, 4u, r.pb_fs); put(o, 5u, r.pb_m);
            put_res(o, 6u, r.r); put(o, 10u, f32(r.flags)); put(o, 11u, r.cs_mr);
        }
        case 16u: {
            put(o, 0u, local_damping(x(a, 0u), x(a, 1u), x(a, 2u)));
            put(o, 1u, particle_critical_step(x(a, 3u), x(a, 4u), x(a, 5u), x(a, 6u)));
            let d = density_scaled(x(a, 3u), x(a, 4u), x(a, 5u), x(a, 6u), x(a, 7u));
            put(o, 2u, d.x); put(o, 3u, d.y);
            put(o, 4u, ball_normal_stiffness(x(a, 8u)));
            put(o, 5u, pair_friction(x(a, 9u), x(a, 10u)));
        }
        case 17u: {
            // m_old, ks, dtheta, mu_r, r_a, r_b, fn, mu_r_b
            let rb = effective_radius(x(a, 4u), x(a, 5u));
            let mu_r = pair_rolling(x(a, 3u), x(a, 7u));
            put(o, 0u, rb); put(o, 1u, rolling_stiffness(x(a, 1u), rb)); put(o, 2u, mu_r);
            put(o, 3u, rolling_moment(x(a, 0u), rolling_stiffness(x(a, 1u), rb), x(a, 2u), mu_r, rb, x(a, 6u)));
        }
        default: {}
    }
}

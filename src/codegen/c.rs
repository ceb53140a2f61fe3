//! C99 output: `PREFIX.h`, `PREFIX.c` (no allocation, no globals, only `<math.h>`) and
//! `example_main.c`.

use super::emit::Em;
use super::plan::{FieldKind, Plan};
use super::{CodegenError, GeneratedFile, Lang};
use crate::observer::StepMethod;

fn comment(lines: &[String]) -> String {
    let mut s = String::from("/*\n");
    for l in lines {
        s.push_str(" * ");
        s.push_str(l);
        s.push('\n');
    }
    s.push_str(" */\n");
    s
}

pub(crate) fn files(plan: &Plan) -> Result<Vec<GeneratedFile>, CodegenError> {
    let p = &plan.opts.prefix;
    let up = p.to_uppercase();
    let em0 = Em::new(Lang::C, plan.opts.float);
    let ty = em0.ty();
    let lay = &plan.lay;
    let (nu, ny) = (plan.nu(), plan.ny());
    let mut header_lines = plan.header_lines();
    header_lines.push(String::new());
    header_lines.push(format!(
        "Use: {p}_init(&st, &params, &gains, xi0) once, then {p}_step(&st, u, y) once per sample;"
    ));
    header_lines.push(format!(
        "{p}_x_hat(&st) and {p}_theta_hat(&st) are the estimates at the last sample. The first"
    ));
    header_lines.push(
        "step only takes in the first sample (it computes the estimates at t = 0 and integrates nothing)."
            .to_string(),
    );

    // Header.
    let mut h = comment(&header_lines);
    h.push_str(&format!("#ifndef {up}_H\n#define {up}_H\n\n"));
    h.push_str(&format!(
        "#define {up}_N {}      /* states x */\n#define {up}_NU {nu}     /* inputs u */\n#define {up}_NY {ny}     /* outputs y */\n#define {up}_NZ {}     /* coordinates z, entries of theta and xi */\n#define {up}_DIM {}    /* observer state */\n#define {up}_DT {:?}  /* the sample period the step is built for [s] */\n\n",
        lay.n,
        lay.nz,
        lay.dim,
        plan.opts.dt
    ));
    h.push_str(
        "/* The model's parameters (a family of plants shares one build). */\ntypedef struct {\n",
    );
    if plan.params.is_empty() {
        h.push_str(if plan.opts.fold_parameters {
            "    char unused_; /* parameters folded into the code (--fold-parameters) */\n"
        } else {
            "    char unused_; /* the model has no parameters */\n"
        });
    }
    for (name, _, v) in &plan.params {
        h.push_str(&format!("    {ty} {name}; /* default {v:?} */\n"));
    }
    h.push_str(&format!("}} {p}_params;\n\n"));
    h.push_str(
        "/* The estimator's gains (a run-time argument of init unless --fold-gains). */\ntypedef struct {\n",
    );
    let gains = plan.gain_fields();
    if gains.is_empty() {
        h.push_str("    char unused_; /* gains folded into the code (--fold-gains) */\n");
    }
    for f in &gains {
        if f.scalar {
            h.push_str(&format!(
                "    {ty} {}; /* default {:?} */\n",
                f.name, f.values[0]
            ));
        } else {
            h.push_str(&format!(
                "    {ty} {}[{}]; /* default {:?} */\n",
                f.name,
                f.values.len(),
                f.values
            ));
        }
    }
    h.push_str(&format!("}} {p}_gains;\n\n"));
    h.push_str("/* The observer's whole state: fixed size, no pointers, copy it to checkpoint. */\ntypedef struct {\n");
    for (name, kind, len) in plan.fields() {
        let t = match kind {
            FieldKind::Float => ty.to_string(),
            FieldKind::Bool | FieldKind::Count => "int".to_string(),
            FieldKind::Params => format!("{p}_params"),
            FieldKind::Gains => format!("{p}_gains"),
        };
        if len == 0 {
            h.push_str(&format!("    {t} {name};\n"));
        } else {
            h.push_str(&format!("    {t} {name}[{len}];\n"));
        }
    }
    h.push_str(&format!("}} {p}_state;\n\n"));
    h.push_str(&format!(
        "/* The model's parameter values. */\nvoid {p}_default_params({p}_params *p);\n\
         /* The configured estimator gains (the scenario's or --estimator's). */\nvoid {p}_default_gains({p}_gains *g);\n\
         /* Sets the state up with xi(0) = xi0; returns 0, 1 when xi0 is not finite, or 2 when a\n   gain is out of the estimator's range (as the runtime's constructor checks it). */\n\
         int {p}_init({p}_state *st, const {p}_params *p, const {p}_gains *g, const {ty} xi0[{up}_NZ]);\n\
         /* Takes in one sample: u ({up}_NU entries), y ({up}_NY entries), dt after the last one.\n   Returns 0, or 1 when the observer's state became non-finite (it is left as it was then). */\n\
         int {p}_step({p}_state *st, const {ty} u[], const {ty} y[]);\n\
         /* x_hat ({up}_N entries) and theta_hat ({up}_NZ entries) at the last sample. */\n\
         const {ty} *{p}_x_hat(const {p}_state *st);\nconst {ty} *{p}_theta_hat(const {p}_state *st);\n"
    ));
    if plan.controller.is_some() {
        h.push_str(&format!(
            "/* The scenario's controller (--with-controller): u ({up}_NU entries) from the estimates,\n   y and t of the last sample (call it after {p}_step; apply u over the next interval). */\n\
             void {p}_control(const {p}_state *st, {ty} u[]);\n"
        ));
    }
    h.push_str("\n#endif\n");

    // Source.
    let mut c = comment(&plan.header_lines());
    c.push_str(&format!("#include <math.h>\n#include \"{p}.h\"\n\n"));
    let mut em = Em::new(Lang::C, plan.opts.float);
    em.open(format!(
        "static void {p}_estimate({p}_state *st, {ty} t, const {ty} *u, const {ty} *y, const {ty} *s)"
    ));
    plan.estimate_body(&mut em)?;
    em.close();
    em.line("");
    em.open(format!(
        "static void {p}_derivative({p}_state *st, {ty} t, const {ty} *u, const {ty} *y, const {ty} *s, {ty} *ds)"
    ));
    plan.derivative_body(&mut em)?;
    em.close();
    em.line("");
    em.open(format!("void {p}_default_params({p}_params *p)"));
    if plan.params.is_empty() {
        em.line("p->unused_ = 0;");
    }
    for (name, _, v) in &plan.params {
        let v = em.lit(*v);
        em.line(format!("p->{name} = {v};"));
    }
    em.close();
    em.line("");
    em.open(format!("void {p}_default_gains({p}_gains *g)"));
    if gains.is_empty() {
        em.line("g->unused_ = 0;");
    }
    for f in &gains {
        for (k, v) in f.values.iter().enumerate() {
            let v = em.lit(*v);
            if f.scalar {
                em.line(format!("g->{} = {v};", f.name));
            } else {
                em.line(format!("g->{}[{k}] = {v};", f.name));
            }
        }
    }
    em.close();
    em.line("");
    em.open(format!(
        "int {p}_init({p}_state *st, const {p}_params *p, const {p}_gains *g, const {ty} xi0[{up}_NZ])"
    ));
    em.line("int i;");
    if plan.params.is_empty() {
        em.line("(void)p;");
    }
    if gains.is_empty() {
        em.line("(void)g;");
    }
    em.open(format!("for (i = 0; i < {up}_NZ; ++i)"));
    em.line("if (!isfinite(xi0[i])) return 1;");
    em.close();
    for (cond, _) in plan.gain_checks(&em) {
        em.line(format!("if (!({cond})) return 2;"));
    }
    plan.init_body(&mut em)?;
    em.line("return 0;");
    em.close();
    em.line("");
    // Step.
    let (h1, hh, h6) = plan.step_consts();
    let (h1, hh, h6) = (em.lit(h1), em.lit(hh), em.lit(h6));
    let two = em.lit(2.0);
    em.open(format!(
        "int {p}_step({p}_state *st, const {ty} u[], const {ty} y[])"
    ));
    em.line("int i;");
    em.open("if (!st->started)");
    em.line(format!("for (i = 0; i < {nu}; ++i) st->u[i] = u[i];"));
    em.line(format!("for (i = 0; i < {ny}; ++i) st->y[i] = y[i];"));
    em.line(format!("{p}_estimate(st, st->t, st->u, st->y, st->s);"));
    em.line("st->started = 1;");
    em.line("return 0;");
    em.close();
    em.open("");
    em.line(format!("{ty} k1[{up}_DIM];"));
    // As the runtime's `StateObserver::prepare`: the estimates are computed at the inner
    // stages only when an unwrapped angle must follow every evaluation; otherwise the
    // derivative needs none of them (and a warm-started solver is advanced at samples only).
    let stage_estimates = plan.n_angles > 0;
    let stage = |em: &mut Em, t: &str, s: &str, k: &str| {
        if stage_estimates {
            em.line(format!("{p}_estimate(st, {t}, st->u, st->y, {s});"));
        }
        em.line(format!("{p}_derivative(st, {t}, st->u, st->y, {s}, {k});"));
    };
    match plan.opts.method {
        StepMethod::Rk4 => {
            em.line(format!(
                "{ty} k2[{up}_DIM], k3[{up}_DIM], k4[{up}_DIM], tmp[{up}_DIM];"
            ));
            stage(&mut em, "st->t", "st->s", "k1");
            em.line(format!(
                "for (i = 0; i < {up}_DIM; ++i) tmp[i] = st->s[i] + {hh} * k1[i];"
            ));
            stage(&mut em, &format!("st->t + {hh}"), "tmp", "k2");
            em.line(format!(
                "for (i = 0; i < {up}_DIM; ++i) tmp[i] = st->s[i] + {hh} * k2[i];"
            ));
            stage(&mut em, &format!("st->t + {hh}"), "tmp", "k3");
            em.line(format!(
                "for (i = 0; i < {up}_DIM; ++i) tmp[i] = st->s[i] + {h1} * k3[i];"
            ));
            stage(&mut em, &format!("st->t + {h1}"), "tmp", "k4");
            em.line(format!(
                "for (i = 0; i < {up}_DIM; ++i) st->s[i] = st->s[i] + {h6} * (k1[i] + {two} * k2[i] + {two} * k3[i] + k4[i]);"
            ));
        }
        StepMethod::Euler => {
            stage(&mut em, "st->t", "st->s", "k1");
            em.line(format!(
                "for (i = 0; i < {up}_DIM; ++i) st->s[i] = st->s[i] + {h1} * k1[i];"
            ));
        }
    }
    em.close();
    em.line(format!(
        "for (i = 0; i < {up}_DIM; ++i) if (!isfinite(st->s[i])) return 1;"
    ));
    em.line(format!("for (i = 0; i < {nu}; ++i) st->u[i] = u[i];"));
    em.line(format!("for (i = 0; i < {ny}; ++i) st->y[i] = y[i];"));
    em.line(format!("st->t = st->t + {h1};"));
    em.line(format!("{p}_estimate(st, st->t, st->u, st->y, st->s);"));
    em.line("return 0;");
    em.close();
    em.line("");
    if plan.controller.is_some() {
        em.line("");
        em.open(format!("void {p}_control(const {p}_state *st, {ty} u[])"));
        em.decl("t", "st->t");
        em.line(format!("const {ty} *y = st->y;"));
        plan.control_body(&mut em)?;
        em.close();
        em.line("");
    }
    em.line(format!(
        "const {ty} *{p}_x_hat(const {p}_state *st) {{ return st->x_hat; }}"
    ));
    em.line(format!(
        "const {ty} *{p}_theta_hat(const {p}_state *st) {{ return st->theta_hat; }}"
    ));
    c.push_str(&em.out);

    Ok(vec![
        GeneratedFile {
            name: format!("{p}.h"),
            text: h,
        },
        GeneratedFile {
            name: format!("{p}.c"),
            text: c,
        },
        GeneratedFile {
            name: "example_main.c".to_string(),
            text: example_main(plan),
        },
    ])
}

fn example_main(plan: &Plan) -> String {
    let p = &plan.opts.prefix;
    let up = p.to_uppercase();
    let ty = Em::new(Lang::C, plan.opts.float).ty();
    let lay = &plan.lay;
    let xi0: Vec<String> = plan.xi0.iter().map(|v| format!("{v:?}")).collect();
    let mut head = vec!["t".to_string()];
    head.extend(plan.state_names.iter().map(|s| format!("{s}_hat")));
    head.extend((1..=lay.nz).map(|j| format!("theta{j}_hat")));
    let control_print = if plan.controller.is_some() {
        head.extend(plan.input_names.iter().map(|u| format!("{u}_control")));
        format!(
            "    {{\n        {ty} uc[{up}_NU];\n        {p}_control(st, uc);\n        for (i = 0; i < {up}_NU; ++i) printf(\",%.17g\", (double)uc[i]);\n    }}\n"
        )
    } else {
        String::new()
    };
    let header = head.join(",");
    let input_head = {
        let mut v = vec!["t".to_string()];
        v.extend(plan.input_names.iter().cloned());
        v.extend(plan.output_names.iter().cloned());
        v.join(",")
    };
    format!(
        r#"/*
 * Example and tool for the generated observer {p} (gpebo codegen).
 *
 *   cc -std=c99 -O2 example_main.c {p}.c -o observer -lm
 *   ./observer < samples.csv > estimates.csv
 *       stdin: a header line ({input_head}), then one line per sample, dt = {up}_DT apart
 *       stdout: {header}
 *       ({control_note})
 *   ./observer --bench N
 *       N steps on a fixed periodic test signal; prints us_per_step=...
 *
 * The observer starts from xi(0) as given below (the design's or the scenario's).
 */
#if defined(__unix__) || defined(__APPLE__)
#define _POSIX_C_SOURCE 199309L
#define HAVE_MONOTONIC 1
#endif
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <math.h>
#include "{p}.h"

static const {ty} xi0[{up}_NZ] = {{ {xi0} }};

/* Wall-clock seconds (CLOCK_MONOTONIC where there is one, as the CasADi peer's driver). */
static double now_s(void)
{{
#ifdef HAVE_MONOTONIC
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
#else
    return (double)clock() / CLOCKS_PER_SEC;
#endif
}}

static void print_row(double t, const {p}_state *st)
{{
    int i;
    const {ty} *x = {p}_x_hat(st);
    const {ty} *th = {p}_theta_hat(st);
    printf("%.17g", t);
    for (i = 0; i < {up}_N; ++i) printf(",%.17g", (double)x[i]);
    for (i = 0; i < {up}_NZ; ++i) printf(",%.17g", (double)th[i]);
{control_print}    printf("\n");
}}

int main(int argc, char **argv)
{{
    {p}_params params;
    {p}_gains gains;
    {p}_state st;
    {ty} u[{nu1}], y[{ny1}];
    char line[65536];
    int i;
    {p}_default_params(&params);
    {p}_default_gains(&gains);
    i = {p}_init(&st, &params, &gains, xi0);
    if (i != 0) {{
        fprintf(stderr, i == 1 ? "xi0 is not finite\n" : "a gain is out of the estimator's range\n");
        return 1;
    }}
    for (i = 0; i < {nu1}; ++i) u[i] = 0;
    for (i = 0; i < {ny1}; ++i) y[i] = 0;
    if (argc >= 3 && strcmp(argv[1], "--bench") == 0) {{
        /* A smooth periodic signal, tabulated first so that the loop times the step only. */
        enum {{ K = 4096 }};
        static {ty} tab_u[K][{nu1}], tab_y[K][{ny1}];
        long n = atol(argv[2]), k;
        double c0, c1;
        volatile double sink = 0.0;
        for (k = 0; k < K; ++k) {{
            double w = 6.283185307179586 * (double)k / (double)K;
            for (i = 0; i < {nu1}; ++i) tab_u[k][i] = ({ty})(0.5 * cos(w + i));
            for (i = 0; i < {ny1}; ++i) tab_y[k][i] = ({ty})(0.1 * (i + 1) * sin(w + 0.5 * i) + 0.05 * sin(3.0 * w));
        }}
        c0 = now_s();
        for (k = 0; k < n; ++k) {{
            if ({p}_step(&st, tab_u[k % K], tab_y[k % K]) != 0) {{
                fprintf(stderr, "the observer state became non-finite at step %ld\n", k);
                return 1;
            }}
        }}
        c1 = now_s();
        for (i = 0; i < {up}_N; ++i) sink += {p}_x_hat(&st)[i];
        printf("steps=%ld\nus_per_step=%.4f\nx_hat_sum=%.6g\n", n,
               1e6 * (c1 - c0) / (double)(n > 0 ? n : 1), (double)sink);
        return 0;
    }}
    if (!fgets(line, sizeof line, stdin)) return 0; /* the header line */
    printf("{header}\n");
    while (fgets(line, sizeof line, stdin)) {{
        char *q = line, *end;
        double t = strtod(q, &end);
        if (end == q) continue;
        q = end;
        for (i = 0; i < {nu}; ++i) {{ if (*q == ',') ++q; u[i] = ({ty})strtod(q, &end); q = end; }}
        for (i = 0; i < {ny}; ++i) {{ if (*q == ',') ++q; y[i] = ({ty})strtod(q, &end); q = end; }}
        if ({p}_step(&st, u, y) != 0) {{
            fprintf(stderr, "the observer state became non-finite at t = %g\n", t);
            return 1;
        }}
        print_row(t, &st);
    }}
    return 0;
}}
"#,
        xi0 = xi0.join(", "),
        control_note = if plan.controller.is_some() {
            "the last columns: the controller's u at the estimates of the sample"
        } else {
            "x_hat and theta_hat at each sample"
        },
        nu = plan.nu(),
        ny = plan.ny(),
        nu1 = plan.nu().max(1),
        ny1 = plan.ny().max(1),
    )
}

# Polach creep-law parameters of the four adhesion levels (docs/design.md 3.4).
# mu = mu0 [(1 - A) exp(-B w) + A]; initial slope = (kA + kS)/2 x Kalker's coefficient.
# paper_mu: the friction coefficient the seed paper quotes for each level (sec. II-B).
dry:       # Polach, Wear 258 (2005), dry parameters; initial slope ~5.7 MN (paper: 5.77 MN)
  mu0: 0.55
  kA: 1.00
  kS: 0.40
  A: 0.40
  B_s_m: 0.60
  paper_mu: 0.56
wet:       # Polach, Wear 258 (2005), wet parameters; initial slope ~1.6 MN
  mu0: 0.30
  kA: 0.30
  kS: 0.10
  A: 0.40
  B_s_m: 0.20
  paper_mu: 0.32
low:       # [assumed] interpolated between wet and very low; initial slope ~0.65 MN
  mu0: 0.072
  kA: 0.12
  kS: 0.04
  A: 0.40
  B_s_m: 0.20
  paper_mu: 0.072
very_low:  # [fitted to the paper] initial slope ~0.34 MN (paper: f11 = f22 = 0.339 MN)
  mu0: 0.038
  kA: 0.06
  kS: 0.023
  A: 0.40
  B_s_m: 0.20
  paper_mu: 0.038

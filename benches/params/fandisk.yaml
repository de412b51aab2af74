# Thesis (Hurtado 2018) Tables 7.1-7.6, row "Fandisk" (these are also the built-in defaults).
fleishman: {iterations: 10}
jones: {sigma_f: 1.3, sigma_g: 1.4}
sun: {threshold: 0.55, normal_iterations: 20, vertex_iterations: 40}
bilateral-normal: {sigma_s: 0.35, normal_iterations: 25, vertex_iterations: 20}
l0: {lambda: 0.01, alpha: 0.00346, beta: 0.001, mu_alpha: 0.5, mu_beta: 1.414, beta_max: 1000}
guided: {sigma_c: 2, sigma_s: 0.25, normal_iterations: 25, vertex_iterations: 20}
adaptive: {preset: 7}

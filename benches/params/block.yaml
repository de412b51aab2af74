# Thesis (Hurtado 2018) Tables 7.1-7.6, row "Block". Lengths in mean edge lengths.
fleishman: {iterations: 15}
jones: {sigma_f: 1.3, sigma_g: 1.2}
sun: {threshold: 0.4, normal_iterations: 30, vertex_iterations: 20}
bilateral-normal: {sigma_s: 0.35, normal_iterations: 45, vertex_iterations: 20}
l0: {lambda: 0.55, alpha: 0.00389, beta: 0.001, mu_alpha: 0.5, mu_beta: 1.414, beta_max: 1000}
guided: {sigma_c: 2, sigma_s: 0.3, normal_iterations: 40, vertex_iterations: 30}
adaptive: {preset: 5}

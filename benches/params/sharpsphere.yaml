# SharpSphere: the thesis gives only the adaptive preset (Table 7.9); peers use defaults.
adaptive: {preset: 2}

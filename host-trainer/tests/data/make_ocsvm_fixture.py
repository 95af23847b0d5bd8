"""Writes ocsvm_sklearn.json: scikit-learn OneClassSVM decision values that the Rust solver
(host_trainer::ocsvm) is checked against. Re-run with `python3 make_ocsvm_fixture.py` (needs
numpy and scikit-learn); the Rust test reads only the JSON."""
import json

import numpy as np
import sklearn
from sklearn.svm import OneClassSVM

rng = np.random.default_rng(7)
cases = []
for name, n, d, nu, coef0 in [("poly5_small", 60, 4, 0.5, 1.0), ("poly5_obs19", 150, 19, 0.1, 1.0), ("poly5_coef0_zero", 80, 5, 0.3, 0.0)]:
    centre = rng.normal(size=d)
    x = centre + 0.5 * rng.normal(size=(n, d))
    probe = np.vstack([centre + 0.5 * rng.normal(size=(10, d)), centre + 3.0 * rng.normal(size=(10, d))])
    model = OneClassSVM(kernel="poly", degree=5, gamma="scale", coef0=coef0, nu=nu, tol=1e-9, shrinking=False)
    model.fit(x)
    cases.append({
        "name": name,
        "nu": nu,
        "coef0": coef0,
        "degree": 5,
        "gamma": 1.0 / (d * x.var()),
        "train": x.tolist(),
        "probe": probe.tolist(),
        "decision": model.decision_function(probe).tolist(),
        "rho": float(-model.intercept_[0]),
        "n_support": int(model.support_.shape[0]),
    })
with open("ocsvm_sklearn.json", "w") as f:
    json.dump({"sklearn_version": sklearn.__version__, "cases": cases}, f)
print("wrote", len(cases), "cases with scikit-learn", sklearn.__version__)

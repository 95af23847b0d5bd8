"""Writes baselines_sklearn.json: scikit-learn reference values for the per-step baselines of
host_trainer::method (k-th neighbour distance, Ledoit-Wolf shrinkage and Mahalanobis distance,
RBF one-class SVM decision values). Re-run with `python3 make_baselines_fixture.py` (needs
numpy and scikit-learn); the Rust test reads only the JSON."""
import json

import numpy as np
import sklearn
from sklearn.covariance import LedoitWolf
from sklearn.neighbors import NearestNeighbors
from sklearn.svm import OneClassSVM

rng = np.random.default_rng(11)
cases = []
for name, n, d in [("small", 60, 4), ("obs19", 200, 19), ("state38", 150, 38)]:
    # Correlated data: a random linear map of Gaussian noise, plus an offset.
    a = rng.normal(size=(d, d)) / np.sqrt(d)
    x = rng.normal(size=(n, d)) @ a + rng.normal(size=d)
    probe = np.vstack([x[:5] + 0.1 * rng.normal(size=(5, d)), 3.0 * rng.normal(size=(10, d))])
    knn = NearestNeighbors(n_neighbors=5).fit(x)
    dist, _ = knn.kneighbors(probe)
    lw = LedoitWolf().fit(x)
    svm = OneClassSVM(kernel="rbf", gamma="scale", nu=0.5, tol=1e-9, shrinking=False).fit(x)
    cases.append({
        "name": name,
        "train": x.tolist(),
        "probe": probe.tolist(),
        "knn_k": 5,
        "knn_distance": dist[:, -1].tolist(),
        "lw_shrinkage": float(lw.shrinkage_),
        "lw_mahalanobis": lw.mahalanobis(probe).tolist(),
        "rbf_nu": 0.5,
        "rbf_gamma": 1.0 / (d * x.var()),
        "rbf_decision": svm.decision_function(probe).tolist(),
        "rbf_n_support": int(svm.support_.shape[0]),
    })
with open("baselines_sklearn.json", "w") as f:
    json.dump({"sklearn_version": sklearn.__version__, "cases": cases}, f)
print("wrote", len(cases), "cases with scikit-learn", sklearn.__version__)

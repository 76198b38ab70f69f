"""MLflow "model from code" for adhesion classifiers (loaded by ``mlflow.pyfunc.load_model``).

The artifact ``model_dir`` holds our own safe format (:mod:`pipeline.model_io`);
``predict`` returns the per-class probabilities as a DataFrame.
"""

import mlflow
import pandas as pd

from pipeline.model_io import load_model


class AdhesionPyfunc(mlflow.pyfunc.PythonModel):
    def load_context(self, context):
        self.model = load_model(context.artifacts["model_dir"])

    def predict(self, context, model_input, params=None):
        proba = self.model.predict_proba(model_input)
        return pd.DataFrame(proba, columns=[f"p_{int(c)}" for c in self.model.classes_])


mlflow.models.set_model(AdhesionPyfunc())

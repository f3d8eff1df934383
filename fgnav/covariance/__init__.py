"""Covariance analysis of linear-Gaussian models and of fgnav's navigation problem (docs/covariance.md)."""

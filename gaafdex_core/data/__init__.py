"""Datasets: FAH/AGD20K-layout data, correction data, and the synthetic data generator."""

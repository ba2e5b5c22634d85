pub struct BackgroundMode;
pub struct NonlinearFit;
pub fn fit_joint() {}
pub fn fit_sample() {}

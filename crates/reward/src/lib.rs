//! vlpr-reward

% disk-on-incline: Disk of mass m and radius R rolling down an inclined plane without slipping
% Exported by holocon 0.1.0 from disk (holocon export --lang octave).
%
% The worked example of the paper: y is the distance travelled down the incline, theta the rotation
% angle of the disk; rolling without slipping ties them by y = R*theta.
%
% Lagrangian L = (T - V) exp(mu t); equations of motion
%   d/dt dL/d(dot q) - dL/dq = exp(mu t) Q + sum_k lambda_k df_k/dq,
% constraints f_k(q, t) = 0 (index-1 form: J ddot(q) + c = 0).
%
% state (length 4): y, theta, dot(y), dot(theta)
% parameters p (length 4): m = 1.0, R = 0.5, g = 9.81, alpha = 0.5235987755982988
%   m: mass of the disk [kg]
%   R: radius of the disk [m]
%   g: gravitational acceleration [m/s^2]
%   alpha: angle of the incline [rad]
% mu: an argument (the file's value: 0.1)
% multipliers (length 1): lambda_1
%
% form: explicit accelerations and multipliers, as holocon derives them on the constraint manifold:
%   evaluate them at states with f = 0 and J dot(q) + df/dt = 0 (residuals() measures both).
%
% source("FILE.m") (Octave: a script file defining functions); then rhs(t, state, mu, p),
% multipliers(t, state, mu, p) and [f, fdot] = residuals(t, state, p), with column vectors.
1;

function dstate = rhs(t, state, mu, p)
  % d(state)/dt = [dot(q); ddot(q)] at time t (a state on the constraint manifold).
    dstate = zeros(4, 1);
    dstate(1:2) = state(3:4);
    theta_dot = state(4);
    R = p(2);
    g = p(3);
    alpha = p(4);
    w0 = sin(alpha);
    w1 = mu.*theta_dot;
    dstate(3) = -R.*w1 + 2*g.*w0/3;
    dstate(4) = -w1 + 2*g.*w0./(3*R);
end

function lam = multipliers(t, state, mu, p)
  % lambda_1..lambda_m at time t (a state on the constraint manifold).
    lam = zeros(1, 1);
    m = p(1);
    g = p(3);
    alpha = p(4);
    lam(1) = -g.*m.*exp(mu.*t).*sin(alpha)/3;
end

function [pos_residual, vel_residual] = residuals(t, state, p)
  % (f_k(q, t), J dot(q) + df_k/dt): both vanish on the constraint manifold.
    pos_residual = zeros(1, 1);
    vel_residual = zeros(1, 1);
    y = state(1);
    theta = state(2);
    y_dot = state(3);
    theta_dot = state(4);
    R = p(2);
    pos_residual(1) = -R.*theta + y;
    vel_residual(1) = -R.*theta_dot + y_dot;
end
